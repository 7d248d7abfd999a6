"""A map that is republished or updated must not make the patrol forget its obstacles.

Found by review: every message on ``map`` replaced the obstacle layer by an empty one (the
IR hits and the guard's blocks were lost, so a robot stopped by an unmapped obstacle planned
back through it after the next map), and a SLAM node republishing an unchanged map every few
seconds made reference_node prepare it again each time.
"""

import numpy as np
from rclpy.parameter import Parameter

from chaos_patrol.maps import OccupancyMap
from chaos_patrol.nodes.common import occupancy_grid_msg
from chaos_patrol.planning import ObstacleLayer


def _room(res: float, origin=(0.0, 0.0, 0.0)) -> OccupancyMap:
    n = int(round(6.0 / res))
    occ = np.zeros((n, n), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return OccupancyMap(occ, res, origin, name=f'room {res}')


def test_blocks_carry_over_to_a_new_map_by_position_until_they_expire():
    old = ObstacleLayer(_room(0.05))
    old.mark([[2.0, 3.0]], 0.32, until_s=50.0, t=0.0, clear_radii_m=0.1)   # on at t = 10
    old.mark([[4.0, 1.0]], 0.3, until_s=5.0, t=0.0)       # expired by t = 10
    new = ObstacleLayer(_room(0.1, origin=(-0.35, 0.25, 0.0)))   # coarser, shifted
    version = new.version
    new.carry_over(old, t=10.0)
    # brute force: a new cell is blocked iff its centre lies in a stamp still on
    centres = new.grid.cell_centres()
    want = np.hypot(centres[..., 0] - 2.0, centres[..., 1] - 3.0) <= 0.32
    np.testing.assert_array_equal(new.until > 10.0, want)
    assert want.any() and new.version > version
    assert new.blocked_at(np.array([2.0, 3.0]), 10.0)
    assert not new.blocked_at(np.array([4.0, 1.0]), 10.0)
    assert np.all(new.until[want] == 50.0)
    # the stamp itself came over: a beam that sees through it clears it on the new map
    assert len(new) == 1
    assert new.clear_beams([[1.5, 3.0]], [[2.5, 3.0]], 0.05, t=10.0) == 1
    assert new.count(10.0) == 0


def test_reference_node_skips_an_unchanged_map(rclpy_context, monkeypatch):
    from chaos_patrol.nodes import reference_node as rn
    calls = []
    real = rn.prepare
    monkeypatch.setattr(rn, 'prepare', lambda *a, **k: calls.append(1) or real(*a, **k))
    ref = rn.ReferenceNode(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {
            'frame_id': 'odom', 'autostart': False, 'reference.guidance': 'mapped',
            'reference.map.use_map_topic': True}.items()])
    try:
        grid = _room(0.05)
        msg = occupancy_grid_msg(ref.get_clock().now().to_msg(), 'odom', grid)
        ref.on_map(msg)
        assert ref.wait_for_map(20.0)
        ref.on_map(msg)                                   # republished, unchanged
        assert ref.wait_for_map(20.0)
        assert len(calls) == 1 and ref.grid is not None
        changed = _room(0.05)
        changed.occupied[60, 60] = True
        ref.on_map(occupancy_grid_msg(ref.get_clock().now().to_msg(), 'odom', changed))
        assert ref.wait_for_map(20.0)
        assert len(calls) == 2 and ref.grid.occupied[60, 60]
    finally:
        ref.destroy_node()


def test_the_path_keeps_its_blocks_when_the_map_is_replaced():
    from test_guidance import KEY, shipped_design

    from chaos_patrol.reference import SecureReference
    gen = SecureReference(shipped_design(), KEY, start=(1.0, 1.0, 0.0))
    for k in range(50):
        gen.advance(k * 0.02)
    guidance = gen.guidance
    spot = np.array([5.0, 7.0])
    guidance.layer.mark(spot[None, :], 0.4, until_s=guidance.t + 30.0, t=guidance.t)
    before = guidance.layer.count(guidance.t)
    guidance.set_map(guidance.layer.grid)                 # the same map again, as SLAM does
    assert guidance.layer.blocked_at(spot, guidance.t)
    assert guidance.layer.count(guidance.t) == before


def test_a_map_is_prepared_off_the_executor_and_the_newest_one_wins(rclpy_context,
                                                                    monkeypatch):
    # preparing a big SLAM map takes up to a second: the path must go on being published
    # meanwhile, and of maps that come faster than that only the newest is applied
    import threading

    from chaos_patrol.nodes import reference_node as rn
    gate = threading.Event()
    prepared = []
    real = rn.prepare

    def slow_prepare(grid, *a, **k):
        if prepared:                   # the first map goes through; later ones wait
            assert gate.wait(20.0)
        prepared.append(grid.occupied.sum())
        return real(grid, *a, **k)
    monkeypatch.setattr(rn, 'prepare', slow_prepare)
    applied = []
    real_apply = rn.ReferenceNode.apply_map
    monkeypatch.setattr(rn.ReferenceNode, 'apply_map',
                        lambda self, *a: applied.append(1) or real_apply(self, *a))
    ref = rn.ReferenceNode(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {
            'frame_id': 'odom', 'reference.guidance': 'mapped',
            'reference.map.use_map_topic': True, 'start_at_robot_pose': False,
            'reference.start_x_m': 1.0, 'reference.start_y_m': 1.0}.items()])
    try:
        stamp = ref.get_clock().now().to_msg()
        ref.on_map(occupancy_grid_msg(stamp, 'odom', _room(0.05)))
        assert ref.wait_for_map(20.0) and ref.buffer is not None
        maps = []
        for k in range(3):
            grid = _room(0.05)
            grid.occupied[70 + 10 * k:75 + 10 * k, 60:65] = True
            maps.append(grid)
            ref.on_map(occupancy_grid_msg(stamp, 'odom', grid))
        published = ref.published
        for _ in range(5):
            ref.on_timer()             # while the worker is held up
        assert ref.published == published + 5
        assert not ref.grid.occupied[70:100, 60:65].any()
        gate.set()
        assert ref.wait_for_map(20.0)
        np.testing.assert_array_equal(ref.grid.occupied, maps[-1].occupied)
        assert len(applied) == 2         # the first map and the newest (the one between skipped)
        # a map, then the one in use again before the first is prepared: the one in use stays
        gate.clear()
        ref.on_map(occupancy_grid_msg(stamp, 'odom', maps[0]))
        ref.on_map(occupancy_grid_msg(stamp, 'odom', maps[-1]))
        gate.set()
        assert ref.wait_for_map(20.0)
        np.testing.assert_array_equal(ref.grid.occupied, maps[-1].occupied)
        assert len(applied) == 2
        assert ref.buffer is not None and ref.buffer.generator.guidance.layer.grid is ref.grid
    finally:
        gate.set()
        ref.destroy_node()


def test_a_map_that_fails_to_prepare_is_ignored_and_the_old_one_stays(
        rclpy_context, monkeypatch):
    from chaos_patrol.nodes import reference_node as rn
    real = rn.prepare
    ref = rn.ReferenceNode(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {
            'frame_id': 'odom', 'autostart': False, 'reference.guidance': 'mapped',
            'reference.map.use_map_topic': True}.items()])
    try:
        stamp = ref.get_clock().now().to_msg()
        ref.on_map(occupancy_grid_msg(stamp, 'odom', _room(0.05)))
        assert ref.wait_for_map(20.0)
        first = ref.grid

        def broken(*a, **k):
            raise ValueError('a bug in the planner')
        monkeypatch.setattr(rn, 'prepare', broken)
        changed = _room(0.05)
        changed.occupied[60, 60] = True
        ref.on_map(occupancy_grid_msg(stamp, 'odom', changed))
        assert ref.wait_for_map(20.0)             # logged, not raised
        assert ref.grid is first
        monkeypatch.setattr(rn, 'prepare', real)
        ref.on_map(occupancy_grid_msg(stamp, 'odom', changed))   # the same map, working now
        assert ref.wait_for_map(20.0) and ref.grid.occupied[60, 60]
    finally:
        ref.destroy_node()
