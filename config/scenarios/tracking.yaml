# The controller evaluation of issue 12: does the controller track? Paths the robot can
# follow (smooth closed curves, the paper's examples in bumpless form, a path with corners)
# and jump switching apart as a stress case (scored outside the recovery after each jump),
# under the conditions a real robot meets: nominal, +-30 % parameter mismatch, a weak wheel
# from mid-run, transport delay, position noise up to 20 mm, and all of them together.
# The reference is time-scaled by the robot's progress (the progress governor), so a robot
# that cannot keep up is not scored on a speed limit; `progress` in metrics.json says how
# much of the path each controller covered. Ablations: config/scenarios/tracking_ablations.yaml.
# Run (one job; the time for 10 seeds is in docs/evaluation.md):
#   nice -n 19 scripts/dev.sh eval config/scenarios/tracking.yaml     (-> report/eval/tracking)
name: tracking
description: tracking under unknown dynamics, faults and noise, on every kind of path
duration_s: 12.0
rate_hz: 50.0
settle_s: 4.0
preview_s: 0.6
divergence_error_m: 1.0
jump_recovery_s: 1.0
controllers: [t3fpc, t2fpc, npc, kanayama, pure_pursuit]
seeds: 10
# faster adaptation (control.fpc.adaptation_rate, default 2.5), not in the matrix: what it
# trades (a weak wheel, where the NPC wins on smooth curves, against measurement noise, where
# Kanayama would), docs/evaluation.md "The NPC in every cell"; run with
#   scripts/dev.sh eval config/scenarios/tracking.yaml --seeds 3 --no-plots \
#     --controllers t3fpc,t3fpc_mu5,t3fpc_mu10,t3fpc_mu20,npc,kanayama
variants:
  t3fpc_mu5: {controller: t3fpc, fpc: {adaptation_rate: 5.0}}
  t3fpc_mu10: {controller: t3fpc, fpc: {adaptation_rate: 10.0}}
  t3fpc_mu20: {controller: t3fpc, fpc: {adaptation_rate: 20.0}}
first_seed: 0
plot_sigma_m: 0.02
governor: {enabled: true}
references:
  # smooth closed curves in a 6 m x 6 m room; each seed turns them, starts them anywhere and
  # runs them either way round
  - name: circle
    curve: {kind: circle, centre_m: [3.0, 3.0], size_m: [1.5, 1.5], speed_mps: 0.18,
            area_width_m: 6.0, area_height_m: 6.0}
  - name: figure8
    curve: {kind: lissajous, centre_m: [3.0, 3.0], size_m: [2.0, 1.2], frequencies: [1, 2],
            speed_mps: 0.2, area_width_m: 6.0, area_height_m: 6.0}
  # corners: a 2.4 m square, 90 degree corners
  - name: square
    curve: {kind: polygon, centre_m: [3.0, 3.0], speed_mps: 0.15,
            vertices_m: [-1.2, -1.2, 1.2, -1.2, 1.2, 1.2, -1.2, 1.2],
            area_width_m: 6.0, area_height_m: 6.0}
  # the paper's Examples 1 and 2, bumpless (chaos_patrol.evaluation.scenario.EXAMPLES)
  - example1
  - example2
  # the feasible paths of mapped guidance (docs/maps.md) on two shipped maps: the patrol
  # design of config/sim.yaml (two hyperchaotic systems, waypoints among the least recently
  # visited reachable cells, legs planned round the obstacles and rounded into 0.6 m arcs),
  # with legs of 0.8-2 m instead of 2-6 m so that a 12 s run holds turns as well as lines
  - name: room
    config: &mapped
      systems: [hyper_lorenz, hyper_chen]
      switching_signal: '1.1'
      mode_thresholds: [-10.0, 0.0, 10.0]
      mode_x_signals: ['1.4', '2.3', '2.2', '2.1']
      mode_y_signals: ['2.1', '1.3', '2.3', '2.2']
      switching_period_s: 5.0
      guidance: mapped
      mapping: quantile
      randomize_table: true
      randomize_thresholds: true
      chaos_step: 0.025
      area_width_m: 10.0
      area_height_m: 10.0
      margin_m: 0.6
      max_speed_mps: 0.2
      start_x_m: 1.0
      start_y_m: 1.0
      waypoint: {chaos_time_per_switch: 1.0, min_distance_m: 0.8, max_distance_m: 2.0}
      mapped: {corner_radius_m: 0.6, turn_rate_max_rps: 1.0, accel_max_mps2: 0.3}
      map: {yaml_file: room.yaml, robot_radius_m: 0.15, clearance_m: 0.1}
  - name: office
    config:
      <<: *mapped
      area_width_m: 30.0
      area_height_m: 20.0
      start_x_m: 1.0
      start_y_m: 10.0
      waypoint: {chaos_time_per_switch: 1.0, min_distance_m: 0.8, max_distance_m: 2.0,
                 long_min_distance_m: 2.0, long_max_distance_m: 6.0}
      map: {yaml_file: office.yaml, robot_radius_m: 0.15, clearance_m: 0.1}
  # stress: Example 1 with the paper's jumps
  - {name: example1_jumps, base: example1, config: {track: {switching: jump}}, stress: true}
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
  - name: mismatch
    mismatch: {fraction: 0.3}
  - name: weak_wheel
    robot: {fault_wheel: right, fault_efficiency: 0.7, fault_start_s: 6.0}
  - name: delay
    robot: {delay_s: 0.1}
  - name: noise
    noise: {position_sigmas_m: [0.01, 0.02], heading_sigma_rad: 0.01}
  - name: all
    robot: {delay_s: 0.06, fault_wheel: right, fault_efficiency: 0.7, fault_start_s: 6.0}
    mismatch: {fraction: 0.3}
    noise: {position_sigmas_m: [0.02], heading_sigma_rad: 0.01}
