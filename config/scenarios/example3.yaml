# The paper's Example 3, rebuilt (issue 3, section 4): Examples 1 and 2 under unknown dynamics
# (+-30 % parameter mismatch drawn per seed, 60 ms transport delay, the right wheel at 70 %
# from t = 15 s) and Gaussian position noise sigma in {0, 10, 20, 50} mm (heading noise
# 0.01 rad), 20 paired seeds, every controller on the same paths, robots and noise draws.
# 40 s runs keep the full table at about half an hour on 2 cores (docs/evaluation.md).
# Run (2 cores, see docs/evaluation.md for the time):
#   scripts/dev.sh eval config/scenarios/example3.yaml --jobs 2    (-> report/eval/example3)
name: example3
description: Example 3 of Tian et al. 2024 rebuilt - RMS tracking error under position noise
references: [example1, example2]
duration_s: 40.0
rate_hz: 50.0
settle_s: 5.0
preview_s: 0.6
divergence_error_m: 1.0
controllers: [t3fpc, t2fpc, npc, kanayama, pure_pursuit]
seeds: 20
first_seed: 0
plot_sigma_m: 0.02
robot:
  delay_s: 0.06
  fault_wheel: right
  fault_efficiency: 0.7
  fault_start_s: 15.0
mismatch:
  fraction: 0.3
noise:
  position_sigmas_m: [0.0, 0.01, 0.02, 0.05]
  heading_sigma_rad: 0.01
control:
  fpc:
    # input ranges of the fuzzy systems: the 5 m x 5 m patrol area of the examples
    position_center_m: [2.5, 2.5]
    position_halfspan_m: 3.0
