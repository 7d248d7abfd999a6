# The paper's Example 1 (Tian et al. 2024): one hyperchaotic Lorenz system; every 5 s, if
# zeta_11 > 0 the reference follows zeta_13, else zeta_14. The paper tracks one coordinate;
# here each mode is an (x, y) pair and the two signals swap axes between modes.
# Use on top of sim.yaml:  scripts/dev.sh demo --params config/sim.yaml --params config/example1.yaml
/**/reference_node:
  ros__parameters:
    reference:
      systems: [hyper_lorenz]
      switching_signal: '1.1'
      mode_thresholds: [0.0]
      mode_x_signals: ['1.4', '1.3']     # zeta_11 <= 0 -> zeta_14 ; zeta_11 > 0 -> zeta_13
      mode_y_signals: ['1.3', '1.4']
      switching_period_s: 5.0
      guidance: track                    # the paper's law: rectangle only, knows no obstacle
      map:
        yaml_file: ''                    # so no map (sim.yaml's room stays the simulated world)
      track:
        switching: jump                  # as in the paper; 'bumpless' avoids the steps
