"""Integration: the real node processes on their own ROS domain, under a namespace.

Bound chosen for "follows the reference": over 22 s, once the controller tracks and the robot
has reached the path (within 30 s), RMSE below 0.15 m and no error above 0.5 m. The robot's
footprint is about 0.2 m across and the reference moves at up to 0.25 m/s, so 0.15 m RMS
means the robot stays on the path within its own width, while a robot that stands still or
drives off loses the reference by metres within seconds (the patrol covers a 10 m square).
The default controller of config/sim.yaml (the type-3 fuzzy predictive one) runs here;
test_integration_fpc.py runs it on the paper's Examples 1 and 2 under noise.
"""

import numpy as np
import pytest

from chaos_patrol.bringup import SIM_NODES, NodeProcesses, free_domain_id
from chaos_patrol.patrol_sim import Recorder
from chaos_patrol.report import resample, rmse

FOLLOW_S = 22.0
CATCH_UP_S = 30.0


@pytest.fixture(scope='module')
def graph(tmp_path_factory, config_dir):
    domain = free_domain_id(1)
    logs = tmp_path_factory.mktemp('logs')
    procs = NodeProcesses(SIM_NODES, [config_dir / 'sim.yaml'], domain, namespace='robot1',
                          log_dir=logs)
    procs.start()
    rec = Recorder('robot1', domain)
    try:
        up = rec.spin_until(lambda: rec.data['truth'] and rec.data['reference'] and
                            rec.data['cmd'], 60.0)
        assert up, f'graph did not come up; exited: {procs.exited()}; logs in {logs}'
        tracking = rec.spin_until(
            lambda: rec.diagnostics.get('robot1/controller_node', (1, ''))[0] == 0, 30.0)
        assert tracking, f'controller never started tracking; logs in {logs}'
        # the reference leaves the dock when reference_node starts; on a loaded machine the
        # controller may start seconds later and first has to catch up
        caught_up = rec.spin_until(lambda: rec.current_error() < 0.1, CATCH_UP_S)
        assert caught_up, f'robot did not reach the path within {CATCH_UP_S} s; logs in {logs}'
        yield procs, rec, logs
    finally:
        procs.stop()
        rec.close()


def test_robot_follows_the_reference_for_20_s(graph):
    procs, rec, logs = graph
    t0 = rec.now()
    rec.spin_for(FOLLOW_S)
    data = resample(rec.series(), t0, rec.now(), 0.02)
    assert not procs.exited(), procs.exited()
    err = data['error']
    assert np.isfinite(err).mean() > 0.95
    assert rmse(err) < 0.15, f'steady RMSE {rmse(err):.3f} m'
    assert np.nanmax(err) < 0.5
    travelled = np.nansum(np.hypot(np.diff(data['x']), np.diff(data['y'])))
    assert travelled > 1.0  # it really moved along the chaotic path
    levels = {name: level for name, (level, _) in rec.diagnostics.items()}
    assert levels.get('robot1/controller_node') == 0
    assert levels.get('robot1/sim_base_node') == 0


def test_killing_the_reference_stops_the_robot(graph):
    procs, rec, logs = graph
    rec.spin_for(1.0)
    procs.kill('reference_node')
    t_kill = rec.now()
    rec.spin_for(2.5)
    cmds = rec.series()['cmd']
    after = cmds[0] > t_kill + 0.5 + 0.1  # reference_timeout_s + one control period + latency
    assert after.sum() > 50
    assert np.all(cmds[1][after] == 0.0)
    before = (cmds[0] > t_kill - 1.0) & (cmds[0] < t_kill)
    assert np.abs(cmds[1][before, 0]).max() > 0.0  # it was moving before
    truth_t, truth = rec.series()['truth']
    late = truth_t > t_kill + 1.5
    speed = np.hypot(*np.diff(truth[late, :2], axis=0).T) / np.diff(truth_t[late])
    assert speed.max() < 0.01
    assert 'robot1/controller_node' in rec.diagnostics
    assert rec.diagnostics['robot1/controller_node'][0] == 1  # WARN: reference stale


def test_killing_the_controller_lets_the_base_stop_the_wheels(graph):
    procs, rec, logs = graph
    procs.start('reference_node')
    ok = rec.spin_until(lambda: rec.diagnostics.get('robot1/controller_node', (1, ''))[0] == 0,
                        30.0)
    assert ok, 'controller did not resume after the reference came back'
    rec.spin_for(2.0)
    procs.kill('controller_node')
    t_kill = rec.now()
    stop_by = t_kill + 0.3 + 0.4     # cmd_timeout_s + wheel ramp-down and lag

    def seen_after():                # ground truth of at least 1 s after the stop
        t = [m[0] for m in rec.data['truth']]
        return len(t) > 1 and t[-1] > stop_by + 1.0 and sum(x > stop_by for x in t) > 10
    # the wait, not a fixed 2 s: once (CI on a fresh clone, quiet machine) no ground truth
    # arrived in the 2 s after the kill, and the test failed on an empty array
    assert rec.spin_until(seen_after, 15.0), 'no ground truth after the controller was killed'
    truth_t, truth = rec.series()['truth']
    late = truth_t > stop_by
    speed = np.hypot(*np.diff(truth[late, :2], axis=0).T) / np.diff(truth_t[late])
    assert speed.max() < 0.01
    assert rec.diagnostics['robot1/sim_base_node'][0] == 1  # WARN: no fresh cmd_vel
