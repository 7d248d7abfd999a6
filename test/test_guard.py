"""Safety guard: direction of travel, slow-down ramp, stop, hysteresis, fail-safe readings."""

import math

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build
from chaos_patrol.guard import GuardConfig, SafetyGuard
from chaos_patrol.ranging import SENSOR_NAMES, SENSOR_YAWS

FRONT = [SENSOR_NAMES.index('front_left'), SENSOR_NAMES.index('front_right')]
BACK = [SENSOR_NAMES.index('back_left'), SENSOR_NAMES.index('back_right')]
LEFT = SENSOR_NAMES.index('left_front')


def readings(**by_name):
    r = np.full(len(SENSOR_NAMES), np.inf)
    for name, value in by_name.items():
        r[SENSOR_NAMES.index(name)] = value
    return r


@pytest.fixture
def guard():
    return SafetyGuard(GuardConfig(slowdown_distance_m=0.4, stop_distance_m=0.15,
                                   resume_margin_m=0.05, creep_speed_mps=0.02), SENSOR_YAWS)


def test_clear_passes_command_unchanged(guard):
    assert guard.filter(0.3, 0.5, readings()) == (0.3, 0.5)
    assert guard.state == 'clear' and guard.nearest_m == math.inf


def test_slows_linearly_inside_the_slowdown_distance(guard):
    v, w = guard.filter(0.3, 0.2, readings(front_left=0.275))
    # (0.275 - 0.15) / (0.4 - 0.15) = 0.5
    assert v == pytest.approx(0.15) and w == 0.2
    assert guard.state == 'slowing' and guard.nearest_index == FRONT[0]
    # close to the stop distance the creep speed keeps it closing in
    v, _ = guard.filter(0.3, 0.0, readings(front_right=0.155))
    assert v == pytest.approx(0.02)


def test_stops_in_the_direction_of_travel_only(guard):
    wall = readings(front_left=0.12, front_right=0.13)
    assert guard.filter(0.3, 0.4, wall) == (0.0, 0.4)      # turning away stays allowed
    assert guard.state == 'stopped' and guard.stops == 1
    assert guard.filter(-0.2, 0.0, wall) == (-0.2, 0.0)    # backing off is allowed
    assert guard.state == 'clear'


def test_side_obstacle_does_not_stop_straight_motion(guard):
    assert guard.filter(0.3, 0.0, readings(left_front=0.05)) == (0.3, 0.0)


def test_backward_motion_watches_the_rear_sensors(guard):
    v, _ = guard.filter(-0.3, 0.0, readings(back_left=0.10))
    assert v == 0.0 and guard.nearest_index in BACK


def test_resumes_only_beyond_the_hysteresis_margin(guard):
    guard.filter(0.2, 0.0, readings(front_left=0.14))
    assert guard.state == 'stopped'
    v, _ = guard.filter(0.2, 0.0, readings(front_left=0.19))  # < 0.15 + 0.05
    assert v == 0.0 and guard.state == 'stopped'
    v, _ = guard.filter(0.2, 0.0, readings(front_left=0.21))
    assert v > 0.0 and guard.state == 'slowing'
    assert guard.stops == 1


def test_too_near_and_missing_readings_are_obstacles(guard):
    assert guard.filter(0.2, 0.0, readings(front_left=-math.inf))[0] == 0.0
    g = SafetyGuard(GuardConfig(), SENSOR_YAWS)
    assert g.filter(0.2, 0.0, readings(front_right=math.nan))[0] == 0.0
    lax = SafetyGuard(GuardConfig(unknown_is_obstacle=False), SENSOR_YAWS)
    assert lax.filter(0.2, 0.0, readings(front_right=math.nan))[0] == 0.2


def test_disabled_guard_and_non_finite_commands():
    g = SafetyGuard(GuardConfig(enabled=False), SENSOR_YAWS)
    assert g.filter(0.3, 0.0, readings(front_left=0.0)) == (0.3, 0.0)
    assert g.state == 'disabled'
    g = SafetyGuard(GuardConfig(), SENSOR_YAWS)
    assert g.filter(math.nan, math.inf, readings()) == (0.0, 0.0)


def test_guarded_robot_never_gets_closer_than_the_stop_distance(guard):
    # drive at a wall with a kinematic point robot: the gap closes, then stops near 'stop'
    gap, dt = 1.0, 0.02
    for _ in range(2000):
        v, _ = guard.filter(0.3, 0.0, readings(front_left=gap if gap <= 0.8 else math.inf))
        gap -= v * dt
    assert guard.state == 'stopped'
    assert 0.15 - 0.3 * dt <= gap <= 0.151


def test_config_checks_name_the_field():
    with pytest.raises(ConfigError, match='stop_distance_m'):
        GuardConfig(slowdown_distance_m=0.2, stop_distance_m=0.3)
    with pytest.raises(ConfigError, match='cone_half_angle_rad'):
        build(GuardConfig, {'cone_half_angle_rad': 4.0})
    with pytest.raises(ConfigError, match='sensor_angles_rad'):
        SafetyGuard(GuardConfig(), [])
    with pytest.raises(ValueError, match='readings'):
        SafetyGuard(GuardConfig(), SENSOR_YAWS).filter(0.1, 0.0, [1.0, 2.0])


def test_cone_selects_sensors_by_angle():
    g = SafetyGuard(GuardConfig(cone_half_angle_rad=math.pi / 2), SENSOR_YAWS)
    # with a 90 degree half cone the side sensors count for forward travel as well
    assert g.filter(0.2, 0.0, readings(left_front=0.1))[0] == 0.0
    assert g.nearest_index == LEFT


def test_the_sharp_blind_zone_is_not_clear():
    """Found 9: below 10 cm the Sharp curve folds back, an object there reads as far away,
    and the guard let the robot drive on into it."""
    from chaos_patrol.link.host import BridgeConfig, SharpCalibration
    from chaos_patrol.ranging import SENSOR_YAWS, sharp_output_v
    c = BridgeConfig()
    cal = SharpCalibration(c.ir_calibration_voltage_v, c.ir_calibration_distance_m)
    guard = SafetyGuard(GuardConfig(), SENSOR_YAWS)
    # a person steps in front of the robot: 30, 20, 12, then 4 cm
    readings = []
    for d in (0.30, 0.20, 0.12, 0.04, 0.04, 0.03):
        r = np.full(8, np.inf)
        r[0] = float(cal.ranges([sharp_output_v(d) / 5.0 * 1023], 5.0, 10, 0.10, 0.80)[0])
        readings.append(r[0])
        guard.filter(0.05, 0.0, r)
    assert readings[-1] > 0.15            # the sensor itself says "far" at 3 cm
    assert guard.state == 'stopped'
    assert guard.filter(0.05, 0.0, r) == (0.0, 0.0)
    # backing away releases it after blind_release_steps commands
    for _ in range(GuardConfig().blind_release_steps):
        guard.filter(-0.05, 0.0, np.full(8, np.inf))
    assert not guard.latched.any()
    assert guard.filter(0.05, 0.0, np.full(8, np.inf)) == (0.05, 0.0)


def test_the_emulated_robot_reports_the_sharp_fold_back_and_the_guard_stops_it():
    """The emulator clamped distances below 10 cm to 9 cm, so the blind-zone latch above was
    never exercised on the emulated hardware path. With the sensor's whole curve, a robot
    pushed slowly at a wall reads "far" below 4 cm through the host's own calibration. Found
    on the way: the guard released its latch on the first fold reading in the near band
    (13.5 cm at 4 cm from the wall) and let the robot drive into the wall; now only the
    robot's own motion away releases it."""
    from chaos_patrol.link.emulator import EmulatorConfig, make_emulator
    from chaos_patrol.link.host import BridgeConfig, SharpCalibration
    from chaos_patrol.ranging import SENSOR_NAMES, SENSOR_YAWS, RangingConfig
    c = BridgeConfig()
    cal = SharpCalibration(c.ir_calibration_voltage_v, c.ir_calibration_distance_m)

    def robot_at(x):       # the emulated robot (not started: no pty), 5 m up, facing +x
        return make_emulator(ranging_config=RangingConfig(noise_m=0.0),
                             config=EmulatorConfig(adc_noise_lsb=0.0), pose=(x, 5.0, 0.0)).core
    front = [i for i, yaw in enumerate(SENSOR_YAWS) if abs(yaw) < 1e-9]
    assert front, SENSOR_NAMES
    guard = SafetyGuard(GuardConfig(), SENSOR_YAWS)
    seen, stopped_at = [], None
    for x in np.arange(9.0, 10.0, 0.005):        # towards the wall at x = 10 m, 5 mm a step
        core = robot_at(x)
        true = core.ir.true_distances(core.sim.pose)[front[0]]
        if not 0.0 <= true < 1.0:                # at (or through) the wall
            break
        r = cal.ranges(core.ir_adc(), 5.0, 10, c.ir_min_range_m, c.ir_max_range_m)
        seen.append((true, float(r[front[0]])))
        if guard.filter(0.05, 0.0, r)[0] == 0.0 and stopped_at is None:
            stopped_at = true
    # from 10 cm down to about 4.5 cm the sensor reads "too close" (-inf); below, the fold
    folded = [(true, reading) for true, reading in seen if true < 0.04]
    assert len(folded) > 5 and all(reading > 0.1 for true, reading in folded), folded
    assert folded[-1][0] < 0.01 and folded[-1][1] > 0.5, folded   # touching it reads "far"
    assert stopped_at is not None and stopped_at > 0.04, (stopped_at, seen[-12:])
    assert guard.filter(0.05, 0.0, r) == (0.0, 0.0)      # and keeps it stopped in the fold


# ---------------------------------------------------------------------- the swept footprint
def drive_past(circle, sweep=True, v=0.2, seconds=8.0):
    """Drive straight along +x from the origin past a round obstacle the forward beams miss,
    through the guard; the closest the footprint's centre came to the obstacle's centre."""
    from chaos_patrol.ranging import SENSOR_XY, IRArray, RangingConfig
    guard = SafetyGuard(GuardConfig(sweep_enabled=sweep), SENSOR_YAWS, SENSOR_XY)
    pose = np.array([50.0, 50.0, 0.0])
    cx, cy = 50.0 + circle[0], 50.0 + circle[1]
    ir = IRArray(build(RangingConfig, {'noise_m': 0.0, 'area_width_m': 100.0,
                                       'area_height_m': 100.0,
                                       'circle_obstacles': [cx, cy, circle[2]]}))
    dt, closest = 0.02, math.inf
    for k in range(int(seconds / dt)):
        if k % 2 == 0:
            ranges = ir.ranges(pose)
        u, _ = guard.filter(v, 0.0, ranges)
        pose[0] += u * dt
        closest = min(closest, math.hypot(pose[0] - cx, pose[1] - cy))
    return closest, guard


def test_the_swept_footprint_stops_short_of_an_obstacle_the_forward_beams_miss():
    # centre 0.3 m to the side of the line of travel, radius 0.2: the 0.12 m footprint
    # would graze it, and the beams 4 cm either side of the centre line never see it
    circle = (1.0, 0.3, 0.2)
    reach = circle[2] + GuardConfig().footprint_radius_m
    blind, _ = drive_past(circle, sweep=False)
    assert blind < reach                          # the beams alone let the robot touch it
    closest, guard = drive_past(circle)
    assert closest >= reach and guard.stops >= 1 and guard.state == 'stopped'


def test_an_obstacle_beside_the_line_of_travel_that_the_footprint_clears_never_stops_it():
    closest, guard = drive_past((1.0, 0.45, 0.2))
    assert guard.stops == 0 and closest == pytest.approx(0.45)


def test_the_swept_travel_is_the_closed_form_for_a_point_ahead_and_zero_moving_away():
    from chaos_patrol.ranging import SENSOR_XY
    cfg = GuardConfig()
    g = SafetyGuard(cfg, SENSOR_YAWS, SENSOR_XY)
    reach = cfg.footprint_radius_m + cfg.sweep_margin_m
    # front_left reads 0.2: a point at (0.28, 0.04), touched after 0.28 - sqrt(reach^2-0.04^2)
    travel, i = g.swept_travel(readings(front_left=0.2), 0.2, 0.0)
    assert i == SENSOR_NAMES.index('front_left')
    assert travel == pytest.approx(0.28 - math.sqrt(reach ** 2 - 0.04 ** 2), abs=0.011)
    # driving backwards, or turning on the spot, that point never comes nearer
    assert g.swept_travel(readings(front_left=0.2), -0.2, 0.0) == (math.inf, -1)
    assert g.swept_travel(readings(front_left=0.2), 0.0, 1.0) == (math.inf, -1)


def test_the_swept_travel_on_an_arc_is_where_the_disc_first_touches():
    from chaos_patrol.ranging import SENSOR_XY
    cfg = GuardConfig()
    g = SafetyGuard(cfg, SENSOR_YAWS, SENSOR_XY)
    reach = cfg.footprint_radius_m + cfg.sweep_margin_m
    v, w = 0.2, 0.4                   # a left turn of radius 0.5 m
    r = readings(front_left=0.3)      # a point at (0.38, 0.04), which the turn closes on
    travel, i = g.swept_travel(r, v, w)
    assert i == SENSOR_NAMES.index('front_left')
    # an independent integration of the unicycle in small steps
    p = np.array([0.08 + 0.3, 0.04])
    x = y = th = 0.0
    s, ds, first = 0.0, 1e-4, None
    while s < cfg.slowdown_distance_m and first is None:
        x, y, th = x + ds * math.cos(th), y + ds * math.sin(th), th + ds * w / v
        s += ds
        if math.hypot(*(p - (x, y))) < reach:
            first = s
    assert first is not None and travel == pytest.approx(first, abs=0.011)


def test_sensor_positions_of_the_wrong_shape_are_refused_by_name():
    with pytest.raises(ConfigError, match='sensor_xy_m'):
        SafetyGuard(GuardConfig(), SENSOR_YAWS, np.zeros((3, 2)))


def test_a_latched_sensor_is_released_by_what_the_robot_does_not_by_what_is_asked():
    """Found by review: the latch counted every command with w != 0 as turning away, so a
    controller asking to drive on with w = 0.001 rad/s released a front sensor at contact
    after 20 commands and drove into the object."""
    from chaos_patrol.ranging import SENSOR_YAWS
    cfg = GuardConfig()
    front = np.abs(SENSOR_YAWS) < 1e-9

    def touching():          # the front sensors: too close, then the fold's "nothing"
        g = SafetyGuard(cfg, SENSOR_YAWS)
        r = np.full(8, np.inf)
        r[front] = -np.inf
        g.filter(0.1, 0.0, r)
        return g
    far = np.full(8, np.inf)
    g = touching()
    for _ in range(5 * cfg.blind_release_steps):      # asks to go on, turning a hair
        assert g.filter(0.2, 0.001, far)[0] == 0.0
    assert g.latched[front].all()
    g = touching()
    for _ in range(5 * cfg.blind_release_steps):      # a slow turn on the spot is not enough
        g.filter(0.0, 0.5 * cfg.blind_release_turn_rps, far)
    assert g.latched[front].all()
    for releaser in ((0.0, 2.0 * cfg.blind_release_turn_rps), (-0.05, 0.0)):
        g = touching()
        for _ in range(cfg.blind_release_steps):      # turning on the spot, or backing off
            g.filter(*releaser, far)
        assert not g.latched.any(), releaser
        assert g.filter(0.1, 0.0, far) == (0.1, 0.0)


def test_the_real_robots_guard_sweeps_its_footprint_as_the_simulated_ones_do():
    """Found by review: BridgeCore built its guard without the sensor positions, so the
    footprint sweep (side obstacles, wall ends) ran in simulation only; on the robot
    ``swept_travel`` was always inf."""
    import types

    from chaos_patrol.keys import DEMO_LINK_KEY
    from chaos_patrol.link.host import BridgeConfig, BridgeCore
    from chaos_patrol.ranging import SENSOR_XY, SENSOR_YAWS
    wire = types.SimpleNamespace(send=lambda data: None, drain=lambda: b'', connected=False,
                                 generation=0, decoder=None)
    bridge = BridgeCore(BridgeConfig(), wire, DEMO_LINK_KEY).guard
    sim = SafetyGuard(GuardConfig(), SENSOR_YAWS, SENSOR_XY)     # as sim_base_node builds it
    seen = 0
    for i in range(8):
        r = np.full(8, np.inf)
        r[i] = 0.15
        for w in (-1.0, 1.0):
            got = bridge.swept_travel(r, 0.1, w)
            assert got == sim.swept_travel(r, 0.1, w), (i, w)
            seen += math.isfinite(got[0])
    assert seen >= 4          # the sweep does see obstacles the straight cone would not judge
