# The nonlinear MPC against t3fpc on cells of config/scenarios/tracking.yaml (same seeds,
# paths, robots and noise draws): its 3-9 ms steps keep it out of the full matrix on 2 shared
# cores. A smooth curve and the paper's Example 1, nominal and with every condition at once.
# Run: nice -n 19 scripts/dev.sh eval config/scenarios/tracking_npc.yaml
name: tracking_npc
description: t3fpc and the NPC on a subset of the tracking matrix
duration_s: 12.0
rate_hz: 50.0
settle_s: 4.0
preview_s: 0.6
controllers: [t3fpc, npc]
seeds: 10
plot_sigma_m: 0.02
governor: {enabled: true}
references:
  - name: circle
    curve: {kind: circle, centre_m: [3.0, 3.0], size_m: [1.5, 1.5], speed_mps: 0.18,
            area_width_m: 6.0, area_height_m: 6.0}
  - example1
robot:
  delay_s: 0.02
  fault_wheel: none
mismatch:
  fraction: 0.0
noise:
  position_sigmas_m: [0.0]
  heading_sigma_rad: 0.0
conditions:
  - name: nominal
  - name: all
    robot: {delay_s: 0.06, fault_wheel: right, fault_efficiency: 0.7, fault_start_s: 6.0}
    mismatch: {fraction: 0.3}
    noise: {position_sigmas_m: [0.02], heading_sigma_rad: 0.01}
