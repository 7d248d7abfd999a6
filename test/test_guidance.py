"""Mapped guidance: a path in free space the robot can drive, and recovery from a block."""

import math
from pathlib import Path

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build, load_yaml, merge, ros_section
from chaos_patrol.maps import load_map
from chaos_patrol.planning import PlanningGrid
from chaos_patrol.reference import ReferenceConfig, SecureReference

ROOT = Path(__file__).resolve().parent.parent
KEY = bytes(range(32))


def shipped_design(**changes) -> ReferenceConfig:
    """The reference section of config/sim.yaml (the shipped secure design) with changes."""
    section = ros_section(load_yaml(ROOT / 'config' / 'sim.yaml'), 'reference_node')
    return build(ReferenceConfig, merge(section['reference'], changes), 'reference')


def turn_rate(xy, dt, window=5):
    """Heading change per second over ``window`` samples, where the path moves (rad/s)."""
    d = np.diff(xy, axis=0)
    speed = np.hypot(*d.T) / dt
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    rate = (heading[window:] - heading[:-window]) / (window * dt)
    moving = (speed[window:] > 0.05) & (speed[:-window] > 0.05)
    return np.abs(rate[moving])


@pytest.fixture(scope='module')
def office_run():
    cfg = shipped_design(map={'yaml_file': 'office.yaml'})
    gen = SecureReference(cfg, KEY, start=(1.0, 10.0, 0.0))
    t, xy, _ = gen.trajectory(900.0)
    return cfg, gen, t, xy


def test_the_mapped_path_stays_in_the_inflated_free_space(office_run):
    cfg, gen, t, xy = office_run
    planner = gen.guidance.planner
    assert planner.clearance_at(xy).min() >= cfg.map.inflation_m - 1e-6
    grid = load_map('office.yaml')
    assert not any(grid.footprint_hits(p, cfg.map.robot_radius_m) for p in xy[::25])


def test_the_mapped_path_is_drivable_constant_speed_bounded_turns_no_reversing(office_run):
    cfg, gen, t, xy = office_run
    dt = cfg.sample_period_s
    speed = np.hypot(*np.diff(xy, axis=0).T) / dt
    assert speed.max() <= cfg.max_speed_mps + 1e-9
    accel = np.abs(np.diff(speed)) / dt
    # the walker bounds the change of speed along the curve; a sample's chord across the
    # join of a straight and a tight arc is slightly shorter than the curve (0.2 % measured)
    assert accel.max() <= cfg.mapped.accel_max_mps2 * 1.01
    # no stop anywhere after the start ramp, hence no stop at a corner
    ramp = cfg.max_speed_mps / cfg.mapped.accel_max_mps2
    assert speed[t[1:] > ramp + 0.1].min() > 0.2 * cfg.max_speed_mps
    assert np.median(speed) == pytest.approx(cfg.max_speed_mps, rel=1e-6)
    assert turn_rate(xy, dt).max() <= cfg.mapped.turn_rate_max_rps * 1.05
    # no reversing: consecutive 0.1 s displacements never point more than 90 deg apart
    step = xy[5::5] - xy[:-5:5]
    cos = np.sum(step[1:] * step[:-1], axis=1)
    assert np.all(cos > -1e-12)
    assert gen.guidance.status()['sharp_corners'] == 0


def test_the_mapped_path_covers_the_reachable_office(office_run):
    cfg, gen, t, xy = office_run
    from scipy.spatial import cKDTree
    g = gen.guidance
    nodes = g.planner.node_xy[g.reachable]
    seen = cKDTree(xy[::10]).query(nodes, distance_upper_bound=1.0)[0] <= 1.0
    # 900 s at 0.2 m/s is 180 m: 1 m either side, at most 360 m^2 of the 557 m^2 free, and
    # every leg from one office to another runs along the corridor (34 % measured)
    assert seen.mean() > 0.25
    rooms = {(int(x // 6.0), y > 10.0) for x, y in xy if abs(y - 10.0) > 1.2}
    assert len(rooms) >= 4        # it goes through the 0.8 m doors into the offices


def test_keys_give_different_paths_and_a_key_its_own():
    cfg = shipped_design()
    _, a, _ = SecureReference(cfg, KEY).trajectory(120.0)
    _, a2, _ = SecureReference(cfg, KEY).trajectory(120.0)
    _, b, _ = SecureReference(cfg, bytes(32)).trajectory(120.0)
    np.testing.assert_array_equal(a, a2)
    assert np.max(np.hypot(*(a - b).T)) > 1.0


def test_track_and_waypoint_guidance_refuse_a_map_with_a_clear_message():
    for guidance in ('track', 'waypoint'):
        with pytest.raises(ConfigError, match='rectangle.*guidance: mapped'):
            shipped_design(guidance=guidance)


def test_keep_out_polygons_are_never_entered():
    zone = '4.0,4.0; 8.0,4.0; 8.0,8.0; 4.0,8.0'
    cfg = shipped_design(map={'keep_out': [zone]})
    _, xy, _ = SecureReference(cfg, KEY).trajectory(600.0)
    margin = cfg.map.inflation_m - 0.06
    inside = (xy[:, 0] > 4.0 - margin) & (xy[:, 0] < 8.0 + margin) & \
        (xy[:, 1] > 4.0 - margin) & (xy[:, 1] < 8.0 + margin)
    assert not inside.any()
    assert np.ptp(xy[:, 0]) > 6.0      # still patrols the rest of the room


def test_a_start_outside_free_space_is_refused():
    for start in ((6.0, 4.0), (14.0, 3.0)):   # on the obstacle; outside the room
        with pytest.raises(ConfigError, match='start position'):
            SecureReference(shipped_design(), KEY, start=start)
    SecureReference(shipped_design(), KEY, start=(0.2, 0.2))    # docked in a corner: fine


def test_a_blocked_robot_makes_the_path_hold_then_replan_around_the_block():
    """A robot stuck at its pose: blocked -> hold -> re-planned from the robot, around."""
    cfg = shipped_design()
    gen = SecureReference(cfg, KEY, start=(1.0, 1.0, 0.0))
    dt = cfg.sample_period_s
    pose = np.array([1.0, 1.0, 0.0])
    states, points = [], []
    t = 0.0
    # the robot follows the path for 20 s, then stops dead where it is
    for k in range(int(40.0 / dt)):
        t = k * dt
        s = gen.advance(t)[-1]
        ref = np.array([s.x, s.y])
        if t < 20.0:
            d = ref - pose[:2]
            if np.hypot(*d) > 1e-9:
                pose = np.array([ref[0], ref[1], math.atan2(d[1], d[0])])
        gen.observe(t, pose, float(np.hypot(*(ref - pose[:2]))))
        states.append(gen.guidance.status()['guidance_state'])
        points.append(ref)
    points = np.array(points)
    assert 'blocked' in states and 're-planned' in states
    first_block = states.index('blocked') * dt
    assert 20.0 < first_block <= 20.0 + cfg.mapped.progress_timeout_s + 1.0
    first_replan = states.index('re-planned') * dt
    assert first_replan - first_block == pytest.approx(cfg.mapped.hold_s, abs=0.05)
    # while blocked the path stands still
    held = points[states.index('blocked') + 60:states.index('re-planned')]
    assert np.ptp(held, axis=0).max() < 1e-9
    # after the re-plan it starts again from the robot's position, and leaves it
    k = states.index('re-planned')
    assert np.hypot(*(points[k + 1] - pose[:2])) < 0.01
    assert gen.guidance.status()['replans'] >= 1
    reach = cfg.map.inflation_m + cfg.mapped.block_radius_m
    centre = pose[:2] + reach * np.array([math.cos(pose[2]), math.sin(pose[2])])
    blocked_nodes = gen.guidance.planner.node_xy[gen.guidance.blocked_nodes()]
    assert np.hypot(*(blocked_nodes - centre).T).max() <= reach + 1e-9
    # the new route keeps the inflation from the obstacle assumed there
    after = points[k + 1:]
    assert np.hypot(*(after - centre).T).min() >= reach - 0.1


def test_preparing_a_map_reuses_a_planning_grid():
    cfg = shipped_design()
    grid = load_map('room.yaml')
    pg = PlanningGrid(grid, cfg.map.inflation_m, cfg.mapped.lattice_m)
    a = SecureReference(cfg, KEY, grid=grid, prepared=pg)
    assert a.guidance.planner is pg
    _, xa, _ = a.trajectory(30.0)
    _, xb, _ = SecureReference(cfg, KEY).trajectory(30.0)
    np.testing.assert_array_equal(xa, xb)


# ---------------------------------------------------------------------- target legs
def _visits(xy, dt, targets, radius):
    """Per target, the start times of the robot's visits (entries into the radius) [s]."""
    inside = np.hypot(*(xy[None] - targets[:, None]).transpose(2, 0, 1)) <= radius
    enter = inside[:, 1:] & ~inside[:, :-1]
    return [np.flatnonzero(row) * dt for row in enter]


@pytest.fixture(scope='module')
def room_targets():
    grid = load_map('room.yaml')
    return grid, np.array([(g.x, g.y) for g in grid.targets])


def test_target_legs_visit_every_target_often_and_in_no_fixed_order(room_targets):
    grid, targets = room_targets
    cfg = shipped_design()
    assert cfg.mapped.target_fraction == 0.3
    radius = cfg.mapped.target_radius_m
    runs = {}
    for fraction in (0.0, 0.3, 1.0):
        c = shipped_design(mapped={'target_fraction': fraction})
        gen = SecureReference(c, KEY, grid=grid)
        t, xy, _ = gen.trajectory(1200.0)
        status = gen.guidance.status()
        runs[fraction] = (_visits(xy, c.sample_period_s, targets, radius), status)
    assert runs[0.0][1]['target_legs'] == 0
    assert runs[1.0][1]['target_legs'] == runs[1.0][1]['legs']
    # the share of target legs follows target_fraction (the switching signal's quantile)
    share = runs[0.3][1]['target_legs'] / runs[0.3][1]['legs']
    assert 0.15 < share < 0.45
    # the more target legs, the more visits, and every target gets them
    total = {f: sum(len(v) for v in r[0]) for f, r in runs.items()}
    assert total[0.0] < total[0.3] < total[1.0]
    assert min(len(v) for v in runs[1.0][0]) >= 2 * min(len(v) for v in runs[0.0][0])
    # no fixed order: the target visited after a given one varies
    visits = runs[1.0][0]
    order = sorted((s, k) for k, times in enumerate(visits) for s in times)
    seq = [k for _, k in order]
    following = {a: {b for x, b in zip(seq, seq[1:]) if x == a} for a in set(seq)}
    assert all(len(v) >= 2 for v in following.values())
    # return times are spread (a periodic patrol's would not be)
    gaps = np.concatenate([np.diff(v) for v in visits])
    assert np.std(gaps) > 0.3 * np.mean(gaps)


def test_a_map_without_targets_keeps_the_coverage_waypoints(room_targets):
    grid, _ = room_targets
    bare = type(grid)(grid.occupied, grid.resolution, grid.origin, (), grid.name)
    _, a, _ = SecureReference(shipped_design(), KEY, grid=bare).trajectory(300.0)
    _, b, _ = SecureReference(shipped_design(mapped={'target_fraction': 0.0}), KEY,
                              grid=grid).trajectory(300.0)
    np.testing.assert_array_equal(a, b)
    _, c, _ = SecureReference(shipped_design(), KEY, grid=grid).trajectory(300.0)
    assert np.max(np.hypot(*(a - c).T)) > 1.0


@pytest.mark.parametrize('key, value', [('target_fraction', 1.5), ('target_fraction', -0.1),
                                        ('target_idle_fraction', 0.0),
                                        ('target_radius_m', 0.0)])
def test_bad_target_settings_are_refused_by_name(key, value):
    with pytest.raises(ConfigError, match=key):
        shipped_design(mapped={key: value})


@pytest.mark.parametrize('nonce', [1, 21, 28])
def test_a_new_map_that_cuts_off_the_goal_gives_a_leg_in_its_free_space(nonce):
    # found on the map topic: a box dropped on the route 1.5 m ahead sealed the leg's goal off
    # (or covered it); the leg was re-planned to the goal anyway, and the path snapped across
    # the box to it. These start nonces all did so before the fix.
    from random_maps import INFLATION, RES, along, random_rooms

    from chaos_patrol.maps import OccupancyMap
    from chaos_patrol.reference import load_patrol_map
    design = {'guidance': 'mapped', 'map': {'robot_radius_m': 0.15, 'clearance_m': 0.1}}
    cfg = build(ReferenceConfig, design, 'reference')
    first, dock = random_rooms(np.random.default_rng(2026))
    gen = SecureReference(cfg, KEY, bytes([nonce]) * 16, (dock[0], dock[1], 0.0),
                          grid=load_patrol_map(cfg, first))
    gen.advance(2.0)
    guidance = gen.guidance
    spot = along(np.array(guidance.route), 1.5)
    occ = first.occupied.copy()
    r, c, _ = first.cell_of(spot)
    occ[max(r - 8, 0):r + 8, max(c - 8, 0):c + 8] = True
    second = PlanningGrid(OccupancyMap(occ, RES, first.origin), INFLATION, 0.1)
    guidance.set_map(load_patrol_map(cfg, OccupancyMap(occ, RES, first.origin)))
    gen.advance(2.1)
    assert guidance.diversions == 1
    route = guidance.route
    assert min(second.segment_clearance(a, b) for a, b in zip(route[:-1], route[1:])) >= \
        INFLATION - 1e-6
    samples = np.array([(s.x, s.y) for s in gen.advance(40.0)])
    assert second.clearance_at(samples).min() >= INFLATION - 1e-6


def test_the_targets_follow_a_new_map_and_keep_their_visits():
    # the targets' candidate points and visit-memory slots were those of the first map: a
    # new map that covers part of a target area must take them out of the draw
    from chaos_patrol.maps import OccupancyMap
    cfg = shipped_design(mapped={'target_fraction': 0.5})
    grid = load_map('office.yaml')
    assert grid.targets
    gen = SecureReference(cfg, KEY, start=(2.0, 2.0, 0.0), grid=grid)
    gen.advance(120.0)
    guidance = gen.guidance
    visits = guidance.target_visit.copy()
    assert np.isfinite(visits).any()
    k = int(np.argmax(visits))             # the target visited last: away from the robot now
    target = guidance.target_xy[k]
    occ = grid.occupied.copy()
    r, c, _ = grid.cell_of(target)
    occ[r - 4:r + 30, c - 4:c + 30] = True             # a box over part of its area
    second = OccupancyMap(occ, grid.resolution, grid.origin, grid.targets, 'office, boxed')
    guidance.set_map(second)
    np.testing.assert_array_equal(guidance.target_visit, visits)
    for points, slots in zip(guidance.target_points, guidance.target_slots):
        assert guidance.planner.is_free(points).all()
        np.testing.assert_array_equal(slots, guidance.memory.slot[guidance._cell_indices(points)])
    samples = np.array([(s.x, s.y) for s in gen.advance(400.0)])
    assert guidance.planner.clearance_at(samples).min() >= cfg.map.inflation_m - 1e-6


@pytest.mark.parametrize('power', [0.0, 1.0, 2.0])
def test_a_target_is_drawn_with_the_weight_of_its_idleness(power):
    """With target_idle_power p the x quantile picks target k among the stalest with
    probability (time since its last visit) ** p over the sum (0: uniformly): the share of
    quantiles on a fine grid that land on each target, against the weights worked out here."""
    cfg = shipped_design(mapped={'target_idle_fraction': 0.75, 'target_idle_power': power})
    grid = load_map('office.yaml')
    guidance = SecureReference(cfg, KEY, start=(1.0, 10.0, 0.0), grid=grid).guidance
    n_targets = len(guidance.target_xy)
    assert n_targets == 8
    guidance.t = 1000.0
    guidance.target_visit = np.array([900.0, 10.0, 500.0, -np.inf, 990.0, 200.0, 700.0, 300.0])
    # the 6 stalest (0.75 of 8): never (idle 1000 s since the start), 10, 200, 300, 500, 700
    stalest = [3, 1, 5, 7, 2, 6]
    idle = np.array([1000.0, 990.0, 800.0, 700.0, 500.0, 300.0]) + 1.0
    want = idle ** power / np.sum(idle ** power)
    grid_u = (np.arange(4000) + 0.5) / 4000
    picked = []
    for u in grid_u:
        goal = guidance._draw_target(u, 0.5)
        picked.append(int(np.argmin(np.hypot(*(guidance.target_xy - goal).T))))
    share = np.array([picked.count(k) for k in stalest]) / len(grid_u)
    np.testing.assert_allclose(share, want, atol=1e-3)
    assert not {0, 4} & set(picked)   # the two visited last are never drawn


def test_a_target_leg_is_not_followed_by_another_to_the_same_target():
    """The next leg is drawn before the robot reaches the current leg's target, the stalest,
    which the weighted draw would favour; that target counts as visited from then on (its
    claim), so a target leg never goes straight back to the target the path is already
    heading to, even when only the two stalest targets are candidates."""
    cfg = shipped_design(mapped={'target_fraction': 1.0, 'target_idle_fraction': 0.25,
                                 'target_idle_power': 2.0})
    grid = load_map('office.yaml')
    gen = SecureReference(cfg, KEY, start=(1.0, 10.0, 0.0), grid=grid)
    guidance = gen.guidance
    chosen = []
    extend = guidance._extend_route

    def recording(view):
        ok = extend(view)
        if ok:
            chosen.append(guidance._leg_target)
        return ok

    guidance._extend_route = recording
    gen.advance(1800.0)
    assert len(chosen) > 15 and min(chosen) >= 0
    assert all(a != b for a, b in zip(chosen, chosen[1:])), chosen
    assert len(set(chosen)) == 8   # and every target gets its legs
