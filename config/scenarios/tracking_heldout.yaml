# The held-out check of issue 12 ("a held-out set of other paths and conditions will be run
# against the result"): kinds of path and condition that config/scenarios/tracking.yaml
# lacks, with the package's default controller parameters. NOT TUNED ON: it was written
# before any change it led to, and every such change was checked on tracking.yaml first
# (docs/evaluation.md, "Held-out paths and conditions").
# Paths: a tight ellipse (0.4 m curvature radius at its ends), a 3:2 lissajous in a 20 x 15 m
# area (the position inputs scale from the area), a slow (0.08 m/s) and a fast (0.28 m/s,
# near v_max 0.3) path, a triangle (120 degree turns) and a pentagon (72 degree turns), the
# warehouse map's feasible path, Example 2 in a 12 x 8 m area.
# Conditions: the left wheel at 50 %, 150 ms delay, 30 mm noise, a one-sided mismatch (every
# parameter lower, every parameter higher), a 70 % wheel from 2 s, and all at once.
# Run (one job, about 20-40 min on the shared machine):
#   nice -n 19 scripts/dev.sh eval config/scenarios/tracking_heldout.yaml --no-plots
name: tracking_heldout
description: held-out paths and conditions (not tuned on)
duration_s: 12.0
rate_hz: 50.0
settle_s: 4.0
preview_s: 0.6
divergence_error_m: 1.0
jump_recovery_s: 1.0
controllers: [t3fpc, t2fpc, npc, kanayama, pure_pursuit]
seeds: 5
first_seed: 100
plot_sigma_m: 0.0
governor: {enabled: true}
references:
  # an ellipse of eccentricity 0.9: curvature radius b^2 / a = 0.4 m at the ends of the
  # major axis, 4.4 m at the ends of the minor one
  - name: ellipse_tight
    curve: {kind: ellipse, centre_m: [3.0, 3.0], size_m: [2.0, 0.9], speed_mps: 0.18,
            area_width_m: 6.0, area_height_m: 6.0}
  # a 3:2 lissajous in a 20 x 15 m area
  - name: lissajous32_large
    curve: {kind: lissajous, centre_m: [10.0, 7.5], size_m: [5.5, 4.0], frequencies: [3, 2],
            speed_mps: 0.22, area_width_m: 20.0, area_height_m: 15.0}
  # slow: a small figure eight at 0.08 m/s
  - name: slow_figure8
    curve: {kind: lissajous, centre_m: [2.0, 2.0], size_m: [1.2, 0.8], frequencies: [1, 2],
            speed_mps: 0.08, area_width_m: 4.0, area_height_m: 4.0}
  # fast: an ellipse at 0.28 m/s (v_max 0.3, rim speed 0.4)
  - name: fast_ellipse
    curve: {kind: ellipse, centre_m: [3.0, 3.0], size_m: [2.2, 1.4], speed_mps: 0.28,
            area_width_m: 6.0, area_height_m: 6.0}
  # corners sharper (120 degree turns) and shallower (72 degree turns) than the square's 90
  - name: triangle
    curve: {kind: polygon, centre_m: [3.0, 3.0], speed_mps: 0.15,
            vertices_m: [0.0, 1.4, -1.2124, -0.7, 1.2124, -0.7],
            area_width_m: 6.0, area_height_m: 6.0}
  - name: pentagon
    curve: {kind: polygon, centre_m: [3.0, 3.0], speed_mps: 0.15,
            vertices_m: [0.0, 1.4, -1.3315, 0.4326, -0.8229, -1.1326, 0.8229, -1.1326,
                         1.3315, 0.4326],
            area_width_m: 6.0, area_height_m: 6.0}
  # the warehouse map's feasible path (mapped guidance, the patrol design of config/sim.yaml
  # with legs of 0.8-2 m as in tracking.yaml's room and office)
  - name: warehouse
    config:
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
      area_width_m: 40.0
      area_height_m: 24.0
      margin_m: 0.6
      max_speed_mps: 0.2
      start_x_m: 1.0
      start_y_m: 1.5
      waypoint: {chaos_time_per_switch: 1.0, min_distance_m: 0.8, max_distance_m: 2.0,
                 long_min_distance_m: 2.0, long_max_distance_m: 6.0}
      mapped: {corner_radius_m: 0.6, turn_rate_max_rps: 1.0, accel_max_mps2: 0.3,
               lattice_m: 0.15}
      map: {yaml_file: warehouse.yaml, robot_radius_m: 0.15, clearance_m: 0.1}
  # the paper's Example 2 (bumpless) in a 12 x 8 m area instead of 5 x 5 m
  - name: example2_wide
    base: example2
    config: {area_width_m: 12.0, area_height_m: 8.0, start_x_m: 1.0, start_y_m: 1.0}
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
  - name: weak_left
    robot: {fault_wheel: left, fault_efficiency: 0.5, fault_start_s: 6.0}
  - name: delay150
    robot: {delay_s: 0.15}
  - name: noise30
    noise: {position_sigmas_m: [0.03], heading_sigma_rad: 0.015}
  - name: mismatch_low
    mismatch: {fraction: 0.15, bias: -0.15}
  - name: mismatch_high
    mismatch: {fraction: 0.15, bias: 0.15}
  - name: early_fault
    robot: {fault_wheel: right, fault_efficiency: 0.7, fault_start_s: 2.0}
  - name: all
    robot: {delay_s: 0.15, fault_wheel: left, fault_efficiency: 0.5, fault_start_s: 6.0}
    mismatch: {fraction: 0.3}
    noise: {position_sigmas_m: [0.03], heading_sigma_rad: 0.015}
