"""Whole patrols headless: no collision on the shipped map, no jam at an unmapped obstacle."""

import json
from pathlib import Path

import numpy as np
import pytest

from chaos_patrol.evaluation import patrol_cli
from chaos_patrol.evaluation.patrol import load_setup, run_patrol
from chaos_patrol.evaluation.security import evaluation_key
from chaos_patrol.reference import SecureReference

ROOT = Path(__file__).resolve().parent.parent
SIM = ROOT / 'config' / 'sim.yaml'
KEY = evaluation_key(0, 0, 'patrol')


def test_sim_yaml_patrols_the_room_map_without_collision():
    setup = load_setup([SIM])
    assert setup.reference.guidance == 'mapped'
    assert setup.reference.map.yaml_file == setup.ranging.map_yaml == 'room.yaml'
    result = run_patrol(setup, KEY, 180.0, 'pure_pursuit')
    s = result.summary()
    assert s['collisions'] == 0 and s['stuck_events'] == 0 and s['guard_stops'] == 0
    assert s['distance_m'] > 0.9 * 0.2 * 170.0          # it patrols at the path speed
    assert s['tracking_error_p99_m'] < 0.05             # a drivable path is followed closely


def obstacle_on_the_first_leg(radius_m=0.25, changes=None):
    """A setup with a round obstacle the map does not know squarely on the first leg, 2 m
    out, and that spot."""
    setup = load_setup([SIM], changes)
    gen = SecureReference(setup.reference, KEY, b'', setup.start)
    _, xy, _ = gen.trajectory(30.0)
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    spot = xy[np.searchsorted(travelled, 2.0)]
    changes = {**(changes or {}), 'ranging': {'circle_obstacles': [float(spot[0]),
                                                                   float(spot[1]), radius_m]}}
    return load_setup([SIM], changes), spot


def test_the_ir_layer_plans_round_an_obstacle_missing_from_the_map_before_the_robot_is_there():
    setup, spot = obstacle_on_the_first_leg()
    result = run_patrol(setup, KEY, 120.0, 'pure_pursuit', record_period_s=0.1)
    s = result.summary()
    # seen by the IR, the path turns off in time: no guard stop, no block, no collision
    assert s['diversions'] >= 1
    assert s['guard_stops'] == 0 and s['blocked_episodes'] == 0 and s['collisions'] == 0
    # the robot kept its footprint and some margin off the obstacle, and patrolled on
    d = np.hypot(*(result.pose[:, :2] - spot).T)
    assert d.min() > 0.25 + 0.12 + 0.02
    assert d[-1] > 1.0 and s['distance_m'] > 0.9 * 0.2 * 100.0


def test_an_obstacle_missing_from_the_map_blocks_then_the_patrol_goes_around():
    # without the IR layer the guard's stop is the safety net: blocked, then re-planned
    setup, spot = obstacle_on_the_first_leg(
        changes={'reference': {'mapped': {'ir_memory_s': 0.0}}})
    result = run_patrol(setup, KEY, 120.0, 'pure_pursuit', record_period_s=0.1)
    s = result.summary()
    assert s['guard_stops'] >= 1 and s['blocked_episodes'] >= 1 and s['replans'] >= 1
    assert s['stuck_events'] == 0 and s['longest_stuck_s'] < 30.0
    assert s['collisions'] == 0
    # the states went patrolling -> blocked -> re-planned, and never "patrolling" while the
    # robot stood far off the path for long
    states = list(result.state)
    first = states.index('blocked')
    assert 're-planned' in states[first:]
    far = result.error_m > 0.5
    patrolling_far = far & (result.state == 'patrolling')
    assert patrolling_far.sum() * 0.1 < 5.0
    # and it went on to patrol well away from the obstacle
    d = np.hypot(*(result.pose[:, :2] - spot).T)
    assert d[-1] > 1.0 and s['distance_m'] > 10.0


def test_patrol_cli_writes_runs_and_the_map_plot(tmp_path):
    code = patrol_cli.main(['--map', 'room', '--duration', '20', '--keys', '2',
                            '--controller', 'kanayama', '--out', str(tmp_path)])
    assert code == 0
    runs = json.loads((tmp_path / 'patrol.json').read_text())['runs']
    assert [r['key'] for r in runs] == [0, 1] and all(r['collisions'] == 0 for r in runs)
    assert (tmp_path / 'patrol_room_0.png').stat().st_size > 10_000


@pytest.mark.parametrize('argv, message', [
    (['--map', 'nowhere'], 'nowhere'),
    (['--obstacle', '1,2'], 'X,Y,R'),
    (['--walker', '0.2,0,1,1'], 'R,T,X,Y'),
    (['--walker', '0.2,5,1,1,4,2,2'], 'times must not decrease'),
    (['--walker=-0.2,0,1,1,4,2,2'], 'radius_m'),
    (['--set', 'reference.mapped.hold_s=-1.0'], 'hold_s'),
    (['--set', 'colour.red=1'], 'colour'),
    (['--start', '6.0,4.0,0.0'], 'start position'),
])
def test_patrol_cli_rejects_bad_input_by_name(tmp_path, capsys, argv, message):
    assert patrol_cli.main(argv + ['--duration', '5', '--out', str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
