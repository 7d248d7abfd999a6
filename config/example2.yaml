# The paper's Example 2: hyperchaotic Lorenz (system 1) and hyperchaotic Chen (system 2);
# every 5 s: zeta_11 > 10 -> zeta_21; 0 < zeta_11 <= 10 -> zeta_22; -10 < zeta_11 <= 0 ->
# zeta_23; zeta_11 <= -10 -> zeta_14 (x signals, lowest mode first). y signals are this
# project's choice (METHOD.md section 2).
# Use on top of sim.yaml:  scripts/dev.sh demo --params config/sim.yaml --params config/example2.yaml
/**/reference_node:
  ros__parameters:
    reference:
      systems: [hyper_lorenz, hyper_chen]
      switching_signal: '1.1'
      mode_thresholds: [-10.0, 0.0, 10.0]
      mode_x_signals: ['1.4', '2.3', '2.2', '2.1']
      mode_y_signals: ['2.1', '1.3', '2.3', '2.2']
      switching_period_s: 5.0
      guidance: track                    # the paper's law: rectangle only, knows no obstacle
      map:
        yaml_file: ''                    # so no map (sim.yaml's room stays the simulated world)
      track:
        switching: jump
