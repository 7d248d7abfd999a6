"""serial_bridge_node against the emulated robot over a pty, and the host-side conversions."""

import math

import numpy as np
import pytest

from bridge_harness import BridgeHarness, wait_for
from chaos_patrol.config import ConfigError, build
from chaos_patrol.link import protocol as p
from chaos_patrol.link.host import (BridgeConfig, DriveConfig, SharpCalibration, StepOdometry,
                                    StepRateConverter, wrap_delta)
from chaos_patrol.nodes.common import StartupError
from chaos_patrol.ranging import RangingConfig, sharp_voltage
from chaos_patrol.robot import RobotParams


# --------------------------------------------------------------------------- pure conversions
def test_step_rates_are_the_exact_inverse_kinematics():
    d = DriveConfig(wheel_radius_m=0.033, half_track_m=0.09, steps_per_rev=200, microsteps=8)
    conv = StepRateConverter(d)
    v, w = 0.1, 0.5
    k = 1000 * 200 * 8 / (2 * math.pi)
    expected = (round((v + w * 0.09) / 0.033 * k), round((v - w * 0.09) / 0.033 * k))
    assert conv.to_msps(conv.target_rates(v, w)) == expected == (1118907, 424413)


def test_step_rates_keep_curvature_at_the_rate_limit_and_ramp():
    d = DriveConfig(wheel_rate_max_rps=10.0, wheel_accel_max_rps2=20.0)
    conv = StepRateConverter(d)
    target = conv.target_rates(1.0, 2.0)
    assert max(abs(target)) == pytest.approx(10.0)
    assert target[1] / target[0] == pytest.approx((1.0 - 2.0 * 0.09) / (1.0 + 2.0 * 0.09))
    conv.convert(1.0, 2.0, 0.05)                     # one command period
    assert conv.rates_rps[0] == pytest.approx(1.0)   # 20 rad/s^2 * 0.05 s


def test_sharp_calibration_inverts_the_sensor_curve():
    c = BridgeConfig()
    cal = SharpCalibration(c.ir_calibration_voltage_v, c.ir_calibration_distance_m)
    d = np.array([0.10, 0.17, 0.33, 0.55, 0.79])
    assert cal.distance(sharp_voltage(d)) == pytest.approx(d, abs=2e-3)
    adc = np.round(sharp_voltage(np.array([0.05, 0.3, 2.0])) / 5.0 * 1023)
    r = cal.ranges(adc, 5.0, 10, 0.10, 0.80)
    assert r[0] == -np.inf and r[1] == pytest.approx(0.3, abs=0.01) and r[2] == np.inf


def test_bad_calibration_and_limits_are_named():
    with pytest.raises(ConfigError, match='ir_calibration_voltage_v'):
        build(BridgeConfig, {'ir_calibration_voltage_v': [1.0, 2.0],
                             'ir_calibration_distance_m': [0.1, 0.2]})
    with pytest.raises(ConfigError, match='watchdog_s'):
        build(BridgeConfig, {'watchdog_s': 0.5})
    with pytest.raises(ConfigError, match='link_timeout_s'):
        build(BridgeConfig, {'link_timeout_s': 0.1})


def test_odometry_handles_counter_wrap_and_reboot():
    d = DriveConfig()
    odo = StepOdometry(d, gyro_weight=0.0, bias_gain=0.0)
    assert wrap_delta(-2 ** 31 + 5, 2 ** 31 - 5, 32) == 10
    odo.update(2 ** 31 - 100, 2 ** 31 - 100, 65500, 0.0, 5000)
    assert odo.update(-2 ** 31 + 100, -2 ** 31 + 100, 100, 0.0, 5000)    # both wrapped
    assert odo.pose[0] == pytest.approx(200 / d.steps_per_rad * d.wheel_radius_m)
    assert not odo.update(0, 0, 200, 0.0, 5000)          # counters restarted: rebase
    assert odo.resets == 1


def test_odometry_fuses_the_gyro_for_yaw():
    d = DriveConfig()
    odo = StepOdometry(d, gyro_weight=1.0, bias_gain=0.0)
    odo.update(0, 0, 0, 0.0, 5000)
    odo.update(0, 0, 100, 0.5, 5000)                     # wheels still, gyro 0.5 rad/s
    assert odo.pose[2] == pytest.approx(0.05)
    odo = StepOdometry(d, gyro_weight=0.5, bias_gain=1.0)
    odo.update(0, 0, 0, 0.02, 5000)
    odo.update(0, 0, 100, 0.02, 5000)                    # standing still: bias learnt
    assert odo.gyro_bias == pytest.approx(0.02) and odo.pose[2] == pytest.approx(0.0)


# --------------------------------------------------------------------------- over the pty
@pytest.fixture
def harness_factory(rclpy_context, tmp_path):
    made = []

    def make(**kwargs):
        h = BridgeHarness(rclpy_context, tmp_path, **kwargs)
        made.append(h)
        return h
    yield make
    for h in made:
        h.close()


def test_odometry_follows_the_emulated_robot(harness_factory):
    h = harness_factory(pose=(1.0, 1.0, 0.0))
    assert h.wait_link(True, 5.0)
    h.cmd = (0.12, 0.4)
    assert wait_for(lambda: h.emu.core.sim.t > 0 and h.moving(), 2.0)
    wait_for(lambda: False, 3.0)
    h.cmd = (0.0, 0.0)
    assert wait_for(lambda: not h.moving(), 2.0)
    wait_for(lambda: False, 0.3)                          # let the last telemetry arrive
    truth = h.emu.core.sim.pose
    est = h.node.core.odometry.pose                      # starts at initial_x/y_m = 1, 1
    travelled = 0.12 * 3.0
    assert math.hypot(*(truth[:2] - est[:2])) < 0.03 * travelled + 0.005
    assert abs(math.remainder(truth[2] - est[2], 2 * math.pi)) < 0.03
    assert truth[2] > 0.8                                 # it did turn (~1.2 rad)
    # the published messages: frames, non-zero covariances, imu conventions
    _, odom = h.rx.odom[-1]
    assert odom.header.frame_id == 'odom' and odom.child_frame_id == 'base_link'
    assert min(odom.pose.covariance[i] for i in (0, 7, 35)) > 0.0
    _, imu = h.rx.imu[-1]
    assert imu.orientation_covariance[0] == -1.0
    assert h.executed_matches_sent()[1] == 0
    assert h.node.internal_errors == 0 and h.spin_error is None


def test_commands_arrive_as_exact_step_rates(harness_factory):
    h = harness_factory()
    assert h.wait_link(True, 5.0)
    v, w = 0.1, 0.5
    h.cmd = (v, w)
    prm = RobotParams()
    k = 1000 * prm.steps_per_rev * prm.microsteps / (2 * math.pi)
    expected = (round((v + w * prm.half_track_m) / prm.wheel_radius_m * k),
                round((v - w * prm.half_track_m) / prm.wheel_radius_m * k))

    def steady():
        ex = list(h.emu.core.executed)
        return len(ex) > 3 and all((e.rate_r_msps, e.rate_l_msps) == expected
                                   for e in ex[-3:])
    assert wait_for(steady, 3.0), list(h.emu.core.executed)[-3:]
    assert h.emu.core.executed[-1].flags == p.CommandFlags.ENABLE
    # and the MCU's pulse rate equals the commanded step rate
    assert h.emu.core.sim.pulse_rates[0] * prm.steps_per_rad * 1000 == \
        pytest.approx(expected[0], abs=0.5)


def test_guard_stops_in_front_of_a_wall(harness_factory):
    ranging = RangingConfig(area_width_m=3.0, area_height_m=3.0, noise_m=0.003)
    h = harness_factory(pose=(2.3, 1.5, 0.0), ranging=ranging)
    assert h.wait_link(True, 5.0)
    h.cmd = (0.15, 0.0)
    assert wait_for(h.moving, 2.0)
    # (before the first IR reading the guard holds the robot too: no data, no motion)
    assert wait_for(lambda: h.node.core.guard.state == 'stopped' and not h.moving(), 8.0)
    wait_for(lambda: False, 0.5)
    x = h.emu.core.sim.pose[0]
    front_gap = 3.0 - (x + 0.08)                 # front sensors sit 0.08 m ahead
    stop = h.node.core.config.guard.stop_distance_m
    assert stop - 0.03 <= front_gap <= stop + 0.03, front_gap
    assert wait_for(lambda: h.last_diag() is not None and
                    h.last_diag()[3].get('guard_state') == 'stopped', 2.0)
    fl = h.rx.ranges.get('front_left')
    assert fl is not None and fl.range == pytest.approx(front_gap, abs=0.02)
    assert fl.radiation_type == fl.INFRARED
    # backing off is allowed, and the guard resumes when clear
    h.cmd = (-0.1, 0.0)
    assert wait_for(lambda: h.emu.core.sim.pose[0] < x - 0.05, 3.0)


def test_bad_parameter_is_a_clear_startup_error(rclpy_context, tmp_path):
    from rclpy.parameter import Parameter

    from chaos_patrol.nodes.serial_bridge_node import SerialBridgeNode
    with pytest.raises(StartupError, match='watchdog_s'):
        SerialBridgeNode(context=rclpy_context, parameter_overrides=[
            Parameter('port', value=str(tmp_path / 'none')), Parameter('watchdog_s', value=0.9)])


def test_runtime_parameter_changes_are_checked(harness_factory):
    from rclpy.parameter import Parameter
    h = harness_factory()
    ok = h.node.set_parameters([Parameter('guard.stop_distance_m', value=0.2)])[0]
    assert ok.successful and h.node.core.guard.config.stop_distance_m == 0.2
    bad = h.node.set_parameters([Parameter('guard.stop_distance_m', value=0.5)])[0]
    assert not bad.successful and 'stop_distance_m' in bad.reason
    bad = h.node.set_parameters([Parameter('watchdog_s', value=0.31)])[0]
    assert not bad.successful and 'watchdog_s' in bad.reason
    assert h.node.core.config.watchdog_s == 0.25


def test_robot_yaml_bridge_block_is_valid_and_matches_the_controller(config_dir):
    from chaos_patrol.config import declared_only, load_yaml, ros_section
    data = load_yaml(config_dir / 'robot.yaml')
    c = build(BridgeConfig, declared_only(BridgeConfig, ros_section(data, 'serial_bridge_node')),
              'serial_bridge_node')
    ctrl = ros_section(data, 'controller_node')
    assert c.command_rate_hz == ctrl['rate_hz']          # one command per control step
    rim = c.drive.wheel_rate_max_rps * c.drive.wheel_radius_m
    assert rim == pytest.approx(ctrl['control']['limits']['wheel_speed_max_mps'], rel=0.02)
    ref = ros_section(data, 'reference_node')['reference']
    assert (c.initial_x_m, c.initial_y_m) == (ref['start_x_m'], ref['start_y_m'])
