"""The simulated robot: kinematics, dynamics invariants, limits, delay, faults."""

import math

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build
from chaos_patrol.robot import (DiffDriveSim, RobotParams, _rhs, dynamics,
                                twist_from_wheel_rates, wheel_rates_from_twist)

QUIET = dict(position_noise_m=0.0, heading_noise_rad=0.0, gyro_noise_rps=0.0)


def run(sim, seconds, dt=0.01):
    for _ in range(int(round(seconds / dt))):
        sim.step(dt)


def test_inverse_and_forward_kinematics_are_inverse():
    for v, w in [(0.2, 0.0), (0.0, 1.0), (-0.1, 0.5), (0.3, -2.0)]:
        er, el = wheel_rates_from_twist(v, w, 0.033, 0.09)
        assert twist_from_wheel_rates(er, el, 0.033, 0.09) == pytest.approx((v, w))


def test_straight_line_agrees_with_the_kinematics():
    p = build(RobotParams, {**QUIET, 'coulomb_friction_nm': 0.0, 'viscous_friction_nms': 0.0})
    sim = DiffDriveSim(p, pose=(0.0, 0.0, 0.3))
    sim.set_twist(0.2, 0.0)
    run(sim, 1.0)  # accelerate
    start = sim.pose.copy()
    run(sim, 5.0)
    travelled = sim.pose[:2] - start[:2]
    # v = r (eta_r + eta_l) / 2 along the heading, no turning, no side slip
    assert np.hypot(*travelled) == pytest.approx(1.0, rel=0.01)
    assert math.atan2(travelled[1], travelled[0]) == pytest.approx(0.3, abs=1e-6)
    assert sim.pose[2] == pytest.approx(0.3, abs=1e-9)


def test_turn_in_place_agrees_with_the_kinematics():
    p = build(RobotParams, {**QUIET, 'com_offset_m': 0.0, 'coulomb_friction_nm': 0.0,
                            'viscous_friction_nms': 0.0})
    sim = DiffDriveSim(p, pose=(2.0, 3.0, 0.0))
    sim.set_twist(0.0, 1.0)
    run(sim, 1.0)
    phi0 = sim.state[2]
    run(sim, 2.0)
    assert sim.state[2] - phi0 == pytest.approx(2.0, rel=0.01)
    assert sim.pose[:2] == pytest.approx([2.0, 3.0], abs=1e-9)


def test_kinetic_energy_is_conserved_without_torque():
    """m v_dot - m_c d w^2 = F, I w_dot + m_c d v w = T conserve m v^2/2 + I w^2/2 at F = T = 0."""
    p = build(RobotParams, {'traction_gain_nms': 1e-4, 'viscous_friction_nms': 0.0,
                            'coulomb_friction_nm': 0.0, 'com_offset_m': 0.05})
    r, lt = p.wheel_radius_m, p.half_track_m
    er, el = wheel_rates_from_twist(0.3, 1.5, r, lt)
    x = [0.0, 0.0, 0.0, er, el, er, el]  # shafts match the wheels: no tyre torque
    deriv = _rhs(x, (er, el), p, (1.0, 1.0))
    v, w = twist_from_wheel_rates(er, el, r, lt)
    v_dot, w_dot = twist_from_wheel_rates(deriv[3], deriv[4], r, lt)
    assert abs(w_dot) > 1e-3  # the Coriolis coupling is active
    assert p.mass_kg * v * v_dot + p.inertia_kgm2 * w * w_dot == pytest.approx(0.0, abs=1e-12)


def test_wheel_rate_and_acceleration_limits_are_respected():
    p = build(RobotParams, {**QUIET, 'wheel_rate_max_rps': 5.0, 'wheel_accel_max_rps2': 10.0})
    sim = DiffDriveSim(p)
    sim.set_wheel_rates(100.0, -100.0)
    rates = []
    for _ in range(200):
        sim.step(0.01)
        rates.append(sim.pulse_rates.copy())
    rates = np.array(rates)
    assert np.abs(rates).max() <= 5.0 + 1e-9
    assert np.abs(np.diff(rates, axis=0)).max() <= 10.0 * 0.01 + 1e-9
    assert np.abs(sim.wheel_rates).max() <= 5.0 + 1e-6


def test_delay_postpones_the_command():
    p = build(RobotParams, {**QUIET, 'delay_s': 0.1})
    sim = DiffDriveSim(p)
    sim.set_twist(0.2, 0.0)
    run(sim, 0.09, dt=0.005)
    assert np.all(sim.pulse_rates == 0.0)
    run(sim, 0.03, dt=0.005)
    assert np.all(sim.pulse_rates > 0.0)


def test_actuator_fault_makes_the_robot_curve():
    p = build(RobotParams, {**QUIET, 'fault_wheel': 'right', 'fault_efficiency': 0.5,
                            'fault_start_s': 1.0})
    sim = DiffDriveSim(p)
    sim.set_twist(0.2, 0.0)
    run(sim, 1.0)
    assert abs(sim.pose[2]) < 1e-6
    run(sim, 2.0)
    assert sim.pose[2] < -0.3  # the weak right wheel turns it clockwise


def test_step_counts_follow_the_pulses():
    p = build(RobotParams, QUIET)
    sim = DiffDriveSim(p)
    sim.set_wheel_rates(2 * math.pi, 2 * math.pi)  # one revolution per second
    run(sim, 3.0)
    # the transport delay and the ramp-up (rate^2 / (2 accel)) cost some pulses
    expected = (3.0 - p.delay_s) * p.steps_per_rev * p.microsteps
    ramp = (2 * math.pi) ** 2 / (2 * p.wheel_accel_max_rps2) * p.steps_per_rad
    assert sim.step_counts[0] == pytest.approx(expected - ramp, abs=3)


def test_non_finite_commands_are_not_executed():
    sim = DiffDriveSim(build(RobotParams, QUIET))
    sim.set_wheel_rates(float('nan'), float('inf'))
    run(sim, 0.5)
    assert np.all(sim.pulse_rates == 0.0)
    assert np.all(np.isfinite(sim.state))


def test_measurement_noise_has_the_configured_spread():
    p = build(RobotParams, {'position_noise_m': 0.02})
    sim = DiffDriveSim(p, np.random.default_rng(5), pose=(1.0, 2.0, 0.0))
    poses = np.array([sim.measured_pose() for _ in range(4000)])
    assert poses[:, 0].std() == pytest.approx(0.02, rel=0.08)
    assert poses[:, 0].mean() == pytest.approx(1.0, abs=0.002)


def test_checked_dynamics_rejects_bad_input():
    with pytest.raises(ValueError, match='x must be'):
        dynamics(0.0, [0.0] * 6, [0.0, 0.0], RobotParams())
    with pytest.raises(ValueError, match='non-finite'):
        dynamics(0.0, [float('nan')] + [0.0] * 6, [0.0, 0.0], RobotParams())
    with pytest.raises(ConfigError, match='fault_wheel'):
        build(RobotParams, {'fault_wheel': 'both'})


def _step_oracle(sim, dt):
    """DiffDriveSim.step as it was written first: RK4 on lists through the checked-order
    right-hand side :func:`_rhs` (the oracle of the specialised substeps)."""
    p = sim.params
    n = max(1, math.ceil(dt / p.substep_s - 1e-9))
    h = dt / n
    eff = sim._efficiency()
    for _ in range(n):
        while sim._queue and sim._queue[0][0] <= sim.t + 1e-12:
            sim._target = sim._queue.popleft()[1]
        ramp = p.wheel_accel_max_rps2 * h
        for i in range(2):
            goal = min(max(sim._target[i], -p.wheel_rate_max_rps), p.wheel_rate_max_rps)
            sim._pulse[i] += min(max(goal - sim._pulse[i], -ramp), ramp)
        u = sim._pulse
        x = sim.state
        k1 = _rhs(x, u, p, eff)
        k2 = _rhs([a + 0.5 * h * b for a, b in zip(x, k1)], u, p, eff)
        k3 = _rhs([a + 0.5 * h * b for a, b in zip(x, k2)], u, p, eff)
        k4 = _rhs([a + h * b for a, b in zip(x, k3)], u, p, eff)
        sim.state = [a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                     for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        for i, (eta_i, sh_i) in enumerate(((3, 5), (4, 6))):
            demand = p.traction_gain_nms * (sim.state[sh_i] - sim.state[eta_i])
            if abs(demand) > p.pullout_torque_nm:
                sim.lost_steps[i] += abs(sim.state[sh_i] - sim.state[eta_i]) * h * \
                    p.steps_per_rad
                sim.state[sh_i] = sim.state[eta_i]
            sim._steps[i] += sim._pulse[i] * h * p.steps_per_rad
        sim.t += h


@pytest.mark.parametrize('overrides', [
    {},
    {'fault_wheel': 'left', 'fault_efficiency': 0.6, 'fault_start_s': 7.0,
     'pullout_torque_nm': 0.03, 'traction_torque_max_nm': 0.25, 'com_offset_m': -0.03},
    {'substep_s': 0.0007, 'delay_s': 0.0, 'coulomb_friction_nm': 0.02},
])
def test_the_substeps_reproduce_the_reference_integration(overrides):
    """A 20 s run with changing commands (turns, reversals, a fault, lost steps): the
    specialised substeps follow the list-based RK4 through _rhs to the last bit."""
    p = build(RobotParams, {**QUIET, **overrides})
    fast, slow = DiffDriveSim(p, pose=(1.0, -2.0, 0.4)), DiffDriveSim(p, pose=(1.0, -2.0, 0.4))
    rng = np.random.default_rng(7)
    for k in range(1000):
        if k % 25 == 0:
            v, w = rng.uniform(-0.3, 0.3), rng.uniform(-3.0, 3.0)
            for sim in (fast, slow):
                sim.set_twist(v, w)
        dt = 0.02 if k % 7 else 0.013
        fast.step(dt)
        _step_oracle(slow, dt)
    np.testing.assert_allclose(fast.state, slow.state, rtol=0.0, atol=1e-9)
    assert fast.state == slow.state
    assert fast.lost_steps == slow.lost_steps and fast._steps == slow._steps
    assert fast.t == slow.t
    if 'pullout_torque_nm' in overrides:
        assert min(fast.lost_steps) > 0.0          # the lost-step branch was exercised
