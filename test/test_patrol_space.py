"""The security evaluation on maps: reachable free space, obstacle-aware baselines, targets."""

from pathlib import Path

import numpy as np
import pytest

from chaos_patrol.config import ConfigError
from chaos_patrol.evaluation import baselines as bl
from chaos_patrol.evaluation import coverage as cov
from chaos_patrol.evaluation import security as sec
from chaos_patrol.evaluation.patrol_space import MapSpace
from chaos_patrol.maps import OccupancyMap, Target

ROOT = Path(__file__).resolve().parent.parent
ROOM = str(ROOT / 'config' / 'maps' / 'room.yaml')


def _two_rooms():
    """8 x 4 m, a wall at x = 4 with a 1 m door at y in [1.5, 2.5], and a closed closet."""
    res = 0.05
    occ = np.zeros((82, 162), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    y = (np.arange(82) - 1 + 0.5) * res
    x = (np.arange(162) - 1 + 0.5) * res
    wall = np.abs(x - 4.0) < 0.05
    door = (y > 1.5) & (y < 2.5)
    occ[np.ix_(~door, wall)] = True
    # a closed 1 x 1 m closet in the right room: free inside, unreachable
    box = (np.abs(x - 7.0) <= 0.55) & (np.abs(x - 7.0) >= 0.45)
    occ[np.ix_((y >= 2.5) & (y <= 3.55), box)] = True
    occ[np.ix_((np.abs(y - 2.5) < 0.05) | (np.abs(y - 3.5) < 0.05),
               np.abs(x - 7.0) <= 0.55)] = True
    return OccupancyMap(occ, res, (-res, -res, 0.0), (Target('left', 1.0, 1.0),
                                                      Target('right', 7.0, 1.0)), 'two_rooms')


def test_the_reachable_space_leaves_out_walls_and_a_closed_closet():
    space = MapSpace(_two_rooms(), 0.25, start=(1.0, 1.0))
    assert space.is_free(np.array([[1.0, 1.0], [6.0, 3.0], [4.0, 2.0]])).all()
    assert not space.is_free(np.array([[4.0, 0.5], [7.0, 3.0], [4.1, 3.5]])).any()
    grid = space.coverage_grid(0.5)
    # 8 x 4 m in 0.5 m cells is 128 cells; the cells at least half reachable leave out the
    # wall column, the closet and the outer ring the inflation eats
    assert 60 < grid.n_cells < 100
    assert grid.cell_index(np.array([[7.0, 3.0]]))[0] == -1
    pts = space.sample(np.random.default_rng(1), 500)
    assert space.is_free(pts).all()
    assert 0.3 < np.mean(pts[:, 0] > 4.0) < 0.7      # both rooms, about equally


@pytest.mark.parametrize('name', ['random_waypoints', 'random_walk', 'lawnmower'])
def test_map_baselines_stay_in_free_space_and_reach_the_other_room(name):
    space = MapSpace(_two_rooms(), 0.25, start=(1.0, 1.0))
    rng = np.random.default_rng(3)
    args = (space, np.array([1.0, 1.0]), 0.2, 0.1, 1500.0)
    if name == 'random_waypoints':
        t, xy = bl.space_random_waypoints(*args, rng)
    elif name == 'random_walk':
        t, xy = bl.space_random_walk(*args, rng)
    else:
        t, xy = bl.space_lawnmower(*args, lane_spacing_m=0.5)
    assert space.planner.is_free(xy).all()
    assert np.hypot(*np.diff(xy, axis=0).T).max() <= 0.02 + 1e-9
    assert (xy[:, 0] > 4.5).any() and (xy[:, 0] < 3.5).any()
    if name == 'lawnmower':
        assert cov.coverage(xy, space.coverage_grid(0.5)) > 0.9


def test_the_security_evaluation_on_the_shipped_room_uses_its_free_space_and_targets():
    cfg = sec.load_config({
        'map_file': ROOM, 'n_keys': 2, 'n_model_keys': 1, 'duration_s': 300.0,
        'sample_period_s': 0.2, 'observer_skill': False, 'restart_window_s': 60.0,
        'paths': ['chaotic', 'random_waypoints', 'correlated_random_walk', 'lawnmower'],
        'intrusion': {'duration_s': 700.0, 'attack_durations_s': [60.0]}})
    space = cfg.space()
    for path in cfg.paths:
        _, xy = sec.make_track(cfg, path, 0, duration_s=300.0)
        assert space.planner.is_free(xy).all(), path
        np.testing.assert_allclose(xy[0], cfg.start(), atol=0.05)
    result = sec.run(cfg)
    assert result['target_names'] == ['door', 'safe', 'desk', 'cabinet', 'window']
    assert len(result['targets_xy_m']) == 5
    assert set(result['paths']) == set(cfg.paths)
    assert 'capture_vs_random_waypoints' in result['targets']
    assert 'skill_vs_random_waypoints' not in sec.markdown(result)
    with pytest.raises(ConfigError, match='lorenz'):
        sec.load_config({'map_file': ROOM})
