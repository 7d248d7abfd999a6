"""The IR obstacle layer forgets by ray clearing (docs/maps.md, "Obstacles the map lacks").

A reading that sees through an obstacle the map lacks clears it at once; a beam beside it,
a reading too near, no reading, a +inf without a known range, and the blocks where the
robot got stuck clear nothing. In the closed loop, a person who crosses a door in front of
the robot leaves no blocked patch behind, and the robot goes back through the door; an
obstacle that stays stays blocked while the robot drives past it.
"""

import math

import numpy as np
import pytest
from test_guidance import KEY, shipped_design
from test_patrol import KEY as PATROL_KEY
from test_patrol import SIM, obstacle_on_the_first_leg

from chaos_patrol.evaluation.patrol import Walker, load_setup, run_patrol
from chaos_patrol.ranging import SENSOR_NAMES
from chaos_patrol.reference import SecureReference

MAX_RANGE = 0.8
POSE = np.array([3.0, 7.0, 0.0])            # the room: free for a metre all round
CENTRE = np.array([3.08 + 0.3 + 0.15, 7.04])   # front_left reads 0.3: the obstacle's centre


def readings(**named) -> np.ndarray:
    """+inf (nothing in range) on every sensor but the named ones."""
    r = np.full(len(SENSOR_NAMES), np.inf)
    for name, value in named.items():
        r[SENSOR_NAMES.index(name)] = value
    return r


def make_guidance(**mapped):
    gen = SecureReference(shipped_design(mapped=mapped), KEY, start=(1.0, 1.0, 0.0))
    for k in range(50):
        gen.advance(k * 0.02)
    return gen.guidance


@pytest.fixture
def seen():
    """Guidance whose layer holds one IR obstacle, seen 0.3 m ahead by front_left."""
    g = make_guidance()
    g.sense(g.t, POSE, readings(front_left=0.3), MAX_RANGE)
    # front_right read +inf 8 cm beside it, through it: a hit in the same set wins
    assert len(g.layer) == 1 and g.layer.blocked_at(CENTRE, g.t)
    np.testing.assert_allclose(g.layer.centre[0], CENTRE, atol=1e-9)
    return g


def test_a_reading_that_sees_through_an_ir_obstacle_clears_it_and_the_plans_see_it(seen):
    g = seen
    version = g.layer.version
    assert g.blocked_nodes().any()
    for ranges, max_range in ((readings(), None),                 # +inf, but to where?
                              (np.full(8, -np.inf), MAX_RANGE),   # too near: nothing seen
                              (np.full(8, np.nan), MAX_RANGE)):   # no reading
        g.sense(g.t, POSE, ranges, max_range)
        assert g.layer.blocked_at(CENTRE, g.t), ranges
    assert g.status()['ir_cleared'] == 0
    g.sense(g.t, POSE, readings(), MAX_RANGE)
    assert g.layer.count(g.t) == 0 and len(g.layer) == 0
    assert g.layer.version > version and not g.blocked_nodes().any()
    assert g.status()['ir_cleared'] == 1


def test_beams_beside_an_ir_obstacle_through_its_inflation_clear_nothing(seen):
    g = seen
    before = g.layer.until.copy()
    for dy in (0.25, 0.3, -0.25, -0.3):      # the forward beams 0.21-0.34 m off its centre
        g.sense(g.t, POSE + (0.0, dy, 0.0), readings(), MAX_RANGE)
    np.testing.assert_array_equal(g.layer.until, before)


def test_without_ir_clearing_only_time_forgets():
    g = make_guidance(ir_clearing=False)
    g.sense(g.t, POSE, readings(front_left=0.3), MAX_RANGE)
    g.sense(g.t, POSE, readings(), MAX_RANGE)
    assert g.layer.blocked_at(CENTRE, g.t)
    assert not g.layer.blocked_at(CENTRE, g.t + g.config.ir_memory_s + 1.0)


def test_a_block_where_the_robot_got_stuck_is_not_cleared_by_a_beam():
    # the guard stopped the robot: the block ahead is assumed, no beam saw it (a stop from
    # the side, a low obstacle, the blind band): a free forward beam must not clear it
    g = make_guidance()
    t = g.t
    g.observe(t, POSE, 1.0, guard_stopped=True)
    g.observe(t + g.config.hold_s + 0.1, POSE, 1.0, guard_stopped=True)
    ahead = POSE[:2] + (g.planner.inflation_m + g.config.block_radius_m) * np.array([1, 0])
    assert g.state == 're-planned' and g.layer.blocked_at(ahead, g.t)
    before = g.layer.until.copy()
    g.sense(g.t, POSE, readings(), MAX_RANGE)
    g.sense(g.t, POSE + (0.5, 0.0, 0.0), readings(), MAX_RANGE)   # from inside it
    np.testing.assert_array_equal(g.layer.until, before)


OFFICE_ROOM_START = (3.0, 6.0, math.pi / 2)   # office 1 (south-west), door x in [1.0, 1.8]
CROSSING_S = 16.5                 # the person passes x = 1.4 then, just outside the door


def door_patrol(clearing: bool, duration_s: float):
    """The robot starts in a room of the office; on its way out a person walks past right
    outside the door (1 m/s along the corridor) and on."""
    # the target choice of sim.yaml (the scenario's timing was laid out with it: the office's
    # own, 90 % target legs, first goes to the desk of this very room)
    setup = load_setup([SIM, SIM.parent / 'sim_office.yaml'],
                       {'reference': {'mapped': {'ir_clearing': clearing,
                                                 'target_fraction': 0.3,
                                                 'target_idle_power': 0.0}}})
    setup = type(setup)(**{**setup.__dict__, 'start': OFFICE_ROOM_START})
    person = Walker(0.25, ((CROSSING_S - 1.4, 0.0, 9.35), (CROSSING_S + 4.1, 5.5, 9.35)))
    return run_patrol(setup, PATROL_KEY, duration_s, 'pure_pursuit', record_period_s=0.1,
                      walkers=(person,), watch=[(1.4, 9.0)])


def test_a_person_crossing_the_door_leaves_no_block_and_the_robot_goes_through():
    on = door_patrol(True, 45.0)
    s = on.summary()
    assert s['collisions'] == 0 and s['stuck_events'] == 0
    seen = on.t[on.blocked_cells > 0]
    assert seen.size and CROSSING_S - 1.0 < seen[0] < CROSSING_S + 0.5   # it saw the person
    gone = CROSSING_S + (0.4 + 0.25) / 1.0       # the person's back clears the door opening
    # every blocked cell gone within a second of the beams seeing through
    assert np.all(on.blocked_cells[on.t >= gone + 1.0] == 0)
    assert s['ir_cleared'] > 0 and s['returns'] == 1
    # and the route went back through the door, into the corridor
    out = on.t[on.pose[:, 1] > 9.5]
    assert out.size and out[0] < 35.0
    # without clearing the door stays blocked for ir_memory_s and the robot stays in
    off = door_patrol(False, 45.0)
    assert off.summary()['collisions'] == 0
    assert off.watched[-1, 0] and off.blocked_cells[-1] > 0
    assert np.all(off.pose[:, 1] < 9.0)


def test_an_obstacle_the_map_lacks_stays_blocked_while_the_robot_drives_past_it():
    setup, spot = obstacle_on_the_first_leg()      # 0.25 m, on the first leg, 2 m out
    ring = spot + 0.3 * np.column_stack([np.cos(a := np.linspace(0, 2 * np.pi, 12,
                                                                 endpoint=False)),
                                         np.sin(a)])
    result = run_patrol(setup, PATROL_KEY, 30.0, 'pure_pursuit', record_period_s=0.1,
                        watch=np.vstack([spot, ring]))
    s = result.summary()
    assert s['collisions'] == 0 and s['guard_stops'] == 0 and s['diversions'] >= 1
    d = np.hypot(*(result.pose[:, :2] - spot).T)
    first = int(np.argmax(result.watched[:, 0]))
    assert result.watched[first, 0]
    # from the first sighting on, while the robot is within 1 m (driving round it), the
    # obstacle's place stays blocked
    near = (np.arange(len(d)) >= first) & (d < 1.0)
    assert near.sum() > 30 and result.watched[near, 0].all()
    assert d.min() > 0.25 + 0.12 + 0.02


def test_a_person_crossing_in_front_of_the_robot_is_seen_then_cleared():
    # run_patrol(crossings=...): someone steps out 1.2 m ahead and walks across at 1 m/s
    setup = load_setup([SIM])
    result = run_patrol(setup, PATROL_KEY, 14.0, 'pure_pursuit', record_period_s=0.1,
                        crossings=(6.0,))
    s = result.summary()
    assert s['collisions'] == 0 and s['diversions'] >= 1
    seen = result.t[result.blocked_cells > 0]
    assert seen.size and 6.0 < seen[0] < 7.5
    # the person is past 2 s after stepping out; the beams see through at once after that
    assert s['ir_cleared'] > 0 and np.all(result.blocked_cells[result.t >= 9.0] == 0)
