# The ablations of issue 12: each part of t3fpc switched off in turn (the delay prediction
# of control/delay.py and its fit of the delivered velocities included), under every condition
# of config/scenarios/tracking.yaml at once (+-30 % mismatch, a 70 % wheel from 6 s, 60 ms
# delay, sigma = 20 mm), on a smooth curve, the paper's Example 1 and a cornered path.
# Run: nice -n 19 scripts/dev.sh eval config/scenarios/tracking_ablations.yaml
name: tracking_ablations
description: t3fpc with its adaptation, BBO, predictive term, observer gain or delay prediction off
duration_s: 12.0
rate_hz: 50.0
settle_s: 4.0
preview_s: 0.6
controllers: [t3fpc, t3fpc_no_adaptation, t3fpc_no_bbo, t3fpc_no_predictive,
              t3fpc_no_observer, t3fpc_no_delay_prediction, t3fpc_commanded_prediction]
seeds: 10
plot_sigma_m: 0.02
governor: {enabled: true}
variants:
  t3fpc_no_adaptation: {controller: t3fpc, fpc: {adaptation_rate: 0.0}}
  t3fpc_no_bbo: {controller: t3fpc, fpc: {predictive_part: fixed}}
  t3fpc_no_predictive: {controller: t3fpc, fpc: {predictive_part: 'off'}}
  t3fpc_no_observer: {controller: t3fpc, fpc: {observer_gain: 0.0}}
  t3fpc_no_delay_prediction: {controller: t3fpc, fpc: {loop_delay_s: 0.0,
                                                        loop_delay_estimate: false}}
  # the delay prediction along the commanded velocities instead of the delivered ones
  t3fpc_commanded_prediction: {controller: t3fpc, fpc: {loop_delay_delivered: false}}
references:
  - name: circle
    curve: {kind: circle, centre_m: [3.0, 3.0], size_m: [1.5, 1.5], speed_mps: 0.18,
            area_width_m: 6.0, area_height_m: 6.0}
  - name: square
    curve: {kind: polygon, centre_m: [3.0, 3.0], speed_mps: 0.15,
            vertices_m: [-1.2, -1.2, 1.2, -1.2, 1.2, 1.2, -1.2, 1.2],
            area_width_m: 6.0, area_height_m: 6.0}
  - example1
robot: {delay_s: 0.06, fault_wheel: right, fault_efficiency: 0.7, fault_start_s: 6.0}
mismatch: {fraction: 0.3}
noise: {position_sigmas_m: [0.02], heading_sigma_rad: 0.01}
