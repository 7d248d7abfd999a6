# The paper's Examples 1 and 2 (bumpless) in 30 s runs, 20 seeds, 20 mm position noise: long
# enough that most seeds meet a cusp, where the track law's reference stops and doubles back
# on itself (12 s runs of tracking.yaml seldom do). A point-ahead controller that may reverse
# there settles driving backwards along the path, 2 d_p off it; t3fpc_reverse is t3fpc with
# reverse on (v < 0 allowed), kept to show it (docs/evaluation.md, "Cusps").
# Run: nice -n 19 scripts/dev.sh eval config/scenarios/tracking_cusps.yaml
name: tracking_cusps
description: the examples over 30 s, where the reference doubles back (cusps)
duration_s: 30.0
rate_hz: 50.0
settle_s: 10.0
preview_s: 0.6
controllers: [t3fpc, t3fpc_reverse, t2fpc, kanayama, pure_pursuit]
seeds: 20
plot_sigma_m: 0.02
governor: {enabled: true}
variants:
  t3fpc_reverse: {controller: t3fpc, fpc: {reverse: true}}
references: [example1, example2]
noise:
  position_sigmas_m: [0.02]
