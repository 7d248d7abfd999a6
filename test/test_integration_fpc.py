"""The type-3 fuzzy predictive controller through the real nodes, on the paper's Examples.

Examples 1 and 2 (config/example1.yaml, example2.yaml) with measured-position noise of
sigma = 0.02 m, switching bumpless (the examples' default 'jump' makes the reference itself
leap metres at a switch, which no robot follows, so an RMSE over jumps measures the jumps).
Bound: RMSE below 0.15 m (as test_integration.py) over 15 s on the path. The headless evaluation
holds the quantitative comparison; this checks the node wiring of the default controller.
"""

import numpy as np
import pytest

from chaos_patrol.bringup import SIM_NODES, NodeProcesses, free_domain_id
from chaos_patrol.patrol_sim import Recorder
from chaos_patrol.report import resample, rmse


@pytest.mark.parametrize('example', ['example1', 'example2'])
def test_t3fpc_follows_the_example_under_noise(example, config_dir, tmp_path):
    domain = free_domain_id(4 + (example == 'example2'))
    overrides = {'controller_node': ['control.controller:=t3fpc'],
                 'reference_node': ['reference.track.switching:=bumpless'],
                 'sim_base_node': ['robot.position_noise_m:=0.02']}
    procs = NodeProcesses(SIM_NODES, [config_dir / 'sim.yaml', config_dir / f'{example}.yaml'],
                          domain, overrides=overrides, log_dir=tmp_path)
    procs.start()
    rec = Recorder('', domain)
    try:
        assert rec.spin_until(lambda: rec.diagnostics.get('controller_node', (1, ''))[0] == 0,
                              40.0), f'controller never tracked; logs in {tmp_path}'
        assert rec.spin_until(lambda: rec.current_error() < 0.1, 30.0), 'never reached the path'
        t0 = rec.now()
        rec.spin_for(15.0)
        data = resample(rec.series(), t0, rec.now(), 0.02)
        assert not procs.exited(), procs.exited()
        assert rmse(data['error']) < 0.15, f'RMSE {rmse(data["error"]):.3f} m'
        assert np.all(np.isfinite(data['v_cmd'])) and np.all(np.isfinite(data['w_cmd']))
    finally:
        procs.stop()
        rec.close()
