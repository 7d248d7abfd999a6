# A tiny scenario for the tests: both examples, two noise levels, one seed, a short run.
# Run: scripts/dev.sh eval config/scenarios/smoke.yaml --out /tmp/smoke
name: smoke
description: smoke test of the headless evaluation (seconds, not minutes)
references: [example1, example2]
duration_s: 6.0
rate_hz: 50.0
settle_s: 2.0
controllers: [kanayama, pure_pursuit]
seeds: 1
robot:
  delay_s: 0.04
  fault_wheel: right
  fault_efficiency: 0.8
  fault_start_s: 3.0
mismatch:
  fraction: 0.3
noise:
  position_sigmas_m: [0.0, 0.02]
