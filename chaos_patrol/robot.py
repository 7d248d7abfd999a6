"""The simulated patrol robot (METHOD.md section 1): dynamics the controller does not know.

Two stepper-driven wheels are velocity sources: the MCU issues step pulses at a commanded rate
(ramped by an acceleration limit, after a transport delay); each motor shaft follows the pulse
rate with a first-order lag and drives the body through a compliant tyre contact. The body obeys
the reduced nonholonomic dynamics

    v_dot = F / m + m_c d w^2 / m,        F = (tau_r + tau_l) / r
    w_dot = T / I - m_c d v w / I,        T = l (tau_r - tau_l) / r

(Fierro & Lewis form, centre of mass a distance d ahead of the axle; with zero torque the
kinetic energy m v^2/2 + I w^2/2 is conserved, which the tests check). Tyre torque saturates at
the traction limit (wheel slip); a torque demand above the stepper's pull-out torque loses steps
(the shaft falls back to the wheel's ground speed while the step counter keeps counting pulses).
Viscous and Coulomb friction, an optional actuator fault (one wheel loses efficiency from a
given time) and Gaussian noise on the pose measurement and the gyro complete the model.

The state is ``[x, y, phi, eta_r, eta_l, shaft_r, shaft_l]`` (m, m, rad, rad/s x 4): body wheel
rates eta (rolling without slip gives v = r (eta_r + eta_l) / 2) and motor shaft rates.
Pure numpy/math; no ROS.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import ConfigError, param

STATE_NAMES = ('x', 'y', 'phi', 'eta_r', 'eta_l', 'shaft_r', 'shaft_l')


@dataclass(frozen=True)
class RobotParams:
    """True parameters of the simulated robot (the controller never sees them)."""

    wheel_radius_m: float = param(0.033, 'wheel radius r [m]', low=0.005, high=1.0)
    half_track_m: float = param(0.09, 'half the wheel separation l [m]', low=0.01, high=2.0)
    mass_kg: float = param(1.5, 'total mass m [kg]', low=0.05, high=500.0)
    inertia_kgm2: float = param(0.01, 'yaw inertia I about the axle centre [kg m^2]',
                                low=1e-5, high=100.0)
    platform_mass_kg: float = param(1.2, 'platform mass m_c [kg]', low=0.0, high=500.0)
    com_offset_m: float = param(0.01, 'centre-of-mass offset d ahead of the axle [m]',
                                low=-0.5, high=0.5)
    steps_per_rev: int = param(200, 'full steps per motor revolution (1.8 deg/step)',
                               low=1, high=100000)
    microsteps: int = param(8, 'microsteps per full step', low=1, high=256)
    wheel_rate_max_rps: float = param(12.0, 'largest pulse rate the MCU issues [rad/s]',
                                      low=0.1, high=1000.0)
    wheel_accel_max_rps2: float = param(40.0, 'pulse-rate ramp limit of the MCU [rad/s^2]',
                                        low=0.1, high=10000.0)
    motor_lag_s: float = param(0.03, 'first-order lag of the shaft behind the pulse rate [s]',
                               low=0.001, high=2.0)
    delay_s: float = param(0.02, 'transport delay of wheel commands [s]', low=0.0, high=2.0)
    traction_gain_nms: float = param(0.05, 'tyre torque per rad/s of shaft-ground slip '
                                     '[N m s/rad]', low=1e-4, high=100.0)
    traction_torque_max_nm: float = param(0.25, 'torque beyond which the tyre slips [N m]',
                                          low=1e-4, high=100.0)
    pullout_torque_nm: float = param(0.4, 'stepper pull-out torque; above it steps are lost '
                                     '[N m]', low=1e-4, high=100.0)
    viscous_friction_nms: float = param(0.0005, 'viscous friction per wheel [N m s/rad]',
                                        low=0.0, high=10.0)
    coulomb_friction_nm: float = param(0.002, 'Coulomb friction per wheel [N m]',
                                       low=0.0, high=10.0)
    fault_wheel: str = param('none', 'wheel that loses efficiency: none, right or left',
                             choices=('none', 'right', 'left'))
    fault_efficiency: float = param(0.7, 'fraction of the commanded rate the faulty wheel '
                                    'achieves', low=0.0, high=1.0)
    fault_start_s: float = param(0.0, 'simulation time the fault begins [s]',
                                 low=0.0, high=1e9)
    position_noise_m: float = param(0.003, 'std of the measured position noise [m]',
                                    low=0.0, high=10.0)
    heading_noise_rad: float = param(0.003, 'std of the measured heading noise [rad]',
                                     low=0.0, high=3.0)
    gyro_noise_rps: float = param(0.005, 'std of the gyro noise [rad/s]', low=0.0, high=10.0)
    gyro_bias_rps: float = param(0.0, 'constant gyro bias [rad/s]', low=-1.0, high=1.0)
    substep_s: float = param(0.002, 'RK4 integration step [s]', low=1e-4, high=0.02)

    def __post_init__(self):
        if self.pullout_torque_nm < self.traction_torque_max_nm * 0.1:
            raise ConfigError(f'pullout_torque_nm: {self.pullout_torque_nm} is implausibly '
                              f'small next to traction_torque_max_nm '
                              f'({self.traction_torque_max_nm})')

    @property
    def steps_per_rad(self) -> float:
        """Step pulses (microsteps) per radian of wheel rotation."""
        return self.steps_per_rev * self.microsteps / (2.0 * math.pi)


def wheel_rates_from_twist(v: float, w: float, r: float, half_track: float
                           ) -> tuple[float, float]:
    """Inverse kinematics: wheel rates (right, left) [rad/s] for a twist (v [m/s], w [rad/s])."""
    return (v + w * half_track) / r, (v - w * half_track) / r


def twist_from_wheel_rates(eta_r: float, eta_l: float, r: float, half_track: float
                           ) -> tuple[float, float]:
    """Forward kinematics: (v, w) from the wheel rates (right, left) [rad/s]."""
    return r * (eta_r + eta_l) / 2.0, r * (eta_r - eta_l) / (2.0 * half_track)


def _rhs(x, u, p: RobotParams, efficiency: tuple[float, float], lost: list | None = None):
    """Unchecked right-hand side; ``u`` = pulse rates (right, left) [rad/s]; returns a tuple."""
    _, _, phi, eta_r, eta_l, sh_r, sh_l = x
    r, lt = p.wheel_radius_m, p.half_track_m  # METHOD.md's r and l
    v = r * (eta_r + eta_l) / 2.0
    w = r * (eta_r - eta_l) / (2.0 * lt)
    torques = []
    for eta, sh in ((eta_r, sh_r), (eta_l, sh_l)):
        demand = p.traction_gain_nms * (sh - eta)
        cap = p.traction_torque_max_nm
        tau = cap if demand > cap else (-cap if demand < -cap else demand)
        tau -= p.viscous_friction_nms * eta + p.coulomb_friction_nm * math.tanh(eta / 0.05)
        torques.append(tau)
    tau_r, tau_l = torques
    mcd = p.platform_mass_kg * p.com_offset_m
    v_dot = (tau_r + tau_l) / (p.mass_kg * r) + mcd * w * w / p.mass_kg
    w_dot = lt * (tau_r - tau_l) / (p.inertia_kgm2 * r) - mcd * v * w / p.inertia_kgm2
    eta_r_dot = (v_dot + lt * w_dot) / r
    eta_l_dot = (v_dot - lt * w_dot) / r
    sh_r_dot = (efficiency[0] * u[0] - sh_r) / p.motor_lag_s
    sh_l_dot = (efficiency[1] * u[1] - sh_l) / p.motor_lag_s
    return (v * math.cos(phi), v * math.sin(phi), w, eta_r_dot, eta_l_dot, sh_r_dot, sh_l_dot)


def _fast_rhs(p: RobotParams):
    """:func:`_rhs` specialised to the parameters ``p``, for the RK4 substeps.

    Returns ``deriv(phi, eta_r, eta_l, shaft_r, shaft_l, rate_r, rate_l)`` -> the 7
    derivatives, with ``rate`` the pulse rate times the wheel's efficiency; the same
    operations as :func:`_rhs` in the same order (the products of parameters are the same
    floats whether computed once or per call).
    """
    r, lt = p.wheel_radius_m, p.half_track_m
    two_lt = 2.0 * lt
    gain, cap = p.traction_gain_nms, p.traction_torque_max_nm
    visc, coulomb = p.viscous_friction_nms, p.coulomb_friction_nm
    mcd = p.platform_mass_kg * p.com_offset_m
    m, inertia = p.mass_kg, p.inertia_kgm2
    mr, ir = m * r, inertia * r
    lag = p.motor_lag_s
    cos, sin, tanh = math.cos, math.sin, math.tanh

    def deriv(phi, eta_r, eta_l, sh_r, sh_l, rate_r, rate_l):
        v = r * (eta_r + eta_l) / 2.0
        w = r * (eta_r - eta_l) / two_lt
        demand = gain * (sh_r - eta_r)
        tau_r = cap if demand > cap else (-cap if demand < -cap else demand)
        tau_r -= visc * eta_r + coulomb * tanh(eta_r / 0.05)
        demand = gain * (sh_l - eta_l)
        tau_l = cap if demand > cap else (-cap if demand < -cap else demand)
        tau_l -= visc * eta_l + coulomb * tanh(eta_l / 0.05)
        v_dot = (tau_r + tau_l) / mr + mcd * w * w / m
        w_dot = lt * (tau_r - tau_l) / ir - mcd * v * w / inertia
        return (v * cos(phi), v * sin(phi), w, (v_dot + lt * w_dot) / r,
                (v_dot - lt * w_dot) / r, (rate_r - sh_r) / lag, (rate_l - sh_l) / lag)

    return deriv


def dynamics(t: float, x, u, params: RobotParams) -> np.ndarray:
    """Checked robot dynamics ``f(t, x, u, params)`` (no fault applied).

    Parameters
    ----------
    x : array_like, shape (7,)
        State, see :data:`STATE_NAMES`.
    u : array_like, shape (2,)
        Pulse rates (right, left) [rad/s].
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape != (7,) or u.shape != (2,):
        raise ValueError(f'robot dynamics: x must be (7,), u (2,); got {x.shape}, {u.shape}')
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise ValueError('robot dynamics: non-finite state or input')
    return np.array(_rhs(x, u, params, (1.0, 1.0)))


class DiffDriveSim:
    """The simulated base: owns the true state, the MCU pulse generator and the sensors.

    Parameters
    ----------
    params
        True robot parameters.
    rng
        Random generator for the sensor noise (seed it for reproducible runs).
    pose
        Initial pose (x [m], y [m], phi [rad]).
    """

    def __init__(self, params: RobotParams, rng: np.random.Generator | None = None,
                 pose=(0.0, 0.0, 0.0)):
        self.params = params
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.t = 0.0
        self.state = [float(pose[0]), float(pose[1]), float(pose[2]), 0.0, 0.0, 0.0, 0.0]
        self._target = (0.0, 0.0)
        self._pulse = [0.0, 0.0]
        self._queue: deque = deque()
        self._steps = [0.0, 0.0]
        self.lost_steps = [0.0, 0.0]
        self._rhs_params = None
        self._deriv = None

    # ------------------------------------------------------------------ commands
    def set_wheel_rates(self, rate_r: float, rate_l: float) -> None:
        """Command motor pulse rates (right, left) [rad/s]; applied after ``delay_s``.

        Non-finite values are treated as 0 (the MCU never executes a NaN).
        """
        rr = rate_r if math.isfinite(rate_r) else 0.0
        rl = rate_l if math.isfinite(rate_l) else 0.0
        self._queue.append((self.t + self.params.delay_s, (rr, rl)))

    def set_twist(self, v: float, w: float) -> None:
        """Command a body twist through the nominal inverse kinematics."""
        p = self.params
        self.set_wheel_rates(*wheel_rates_from_twist(v, w, p.wheel_radius_m, p.half_track_m))

    def stop(self) -> None:
        """Command zero pulse rate on both wheels (still ramped by the acceleration limit)."""
        self.set_wheel_rates(0.0, 0.0)

    # ------------------------------------------------------------------ simulation
    def _efficiency(self) -> tuple[float, float]:
        p = self.params
        if p.fault_wheel == 'none' or self.t < p.fault_start_s:
            return 1.0, 1.0
        return (p.fault_efficiency, 1.0) if p.fault_wheel == 'right' else \
            (1.0, p.fault_efficiency)

    def step(self, dt: float) -> None:
        """Advance the simulation by ``dt`` seconds (in RK4 substeps of ``substep_s``).

        The substeps use :func:`_fast_rhs`, the operations of :func:`_rhs` in the same
        order on plain floats, so the trajectory is the same to the last bit.
        """
        p = self.params
        if self._rhs_params is not p:
            self._rhs_params, self._deriv = p, _fast_rhs(p)
        deriv = self._deriv
        n = max(1, math.ceil(dt / p.substep_s - 1e-9))
        h = dt / n
        half = 0.5 * h
        sixth = h / 6.0
        eff_r, eff_l = self._efficiency()
        ramp = p.wheel_accel_max_rps2 * h
        rate_max = p.wheel_rate_max_rps
        gain, pullout = p.traction_gain_nms, p.pullout_torque_nm
        per_rad = p.steps_per_rad
        queue, pulse, steps, lost = self._queue, self._pulse, self._steps, self.lost_steps
        x0, y0, phi, er, el, sr, sl = self.state
        for _ in range(n):
            while queue and queue[0][0] <= self.t + 1e-12:
                self._target = queue.popleft()[1]
            for i in range(2):
                goal = min(max(self._target[i], -rate_max), rate_max)
                pulse[i] += min(max(goal - pulse[i], -ramp), ramp)
            gr, gl = eff_r * pulse[0], eff_l * pulse[1]
            a1, b1, c1, d1, e1, f1, g1 = deriv(phi, er, el, sr, sl, gr, gl)
            a2, b2, c2, d2, e2, f2, g2 = deriv(phi + half * c1, er + half * d1,
                                               el + half * e1, sr + half * f1,
                                               sl + half * g1, gr, gl)
            a3, b3, c3, d3, e3, f3, g3 = deriv(phi + half * c2, er + half * d2,
                                               el + half * e2, sr + half * f2,
                                               sl + half * g2, gr, gl)
            a4, b4, c4, d4, e4, f4, g4 = deriv(phi + h * c3, er + h * d3, el + h * e3,
                                               sr + h * f3, sl + h * g3, gr, gl)
            x0 += sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            y0 += sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            phi += sixth * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
            er += sixth * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
            el += sixth * (e1 + 2.0 * e2 + 2.0 * e3 + e4)
            sr += sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
            sl += sixth * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
            if abs(gain * (sr - er)) > pullout:
                # lost synchronism: the shaft falls back to the wheel's ground speed
                lost[0] += abs(sr - er) * h * per_rad
                sr = er
            if abs(gain * (sl - el)) > pullout:
                lost[1] += abs(sl - el) * h * per_rad
                sl = el
            steps[0] += pulse[0] * h * per_rad
            steps[1] += pulse[1] * h * per_rad
            self.t += h
        self.state = [x0, y0, phi, er, el, sr, sl]

    # ------------------------------------------------------------------ outputs
    @property
    def pose(self) -> np.ndarray:
        """Ground-truth pose (x, y, phi), phi wrapped to (-pi, pi]."""
        x, y, phi = self.state[:3]
        return np.array([x, y, math.atan2(math.sin(phi), math.cos(phi))])

    @property
    def twist(self) -> np.ndarray:
        """Ground-truth body twist (v [m/s], w [rad/s])."""
        p = self.params
        return np.array(twist_from_wheel_rates(self.state[3], self.state[4],
                                               p.wheel_radius_m, p.half_track_m))

    @property
    def wheel_rates(self) -> np.ndarray:
        """Actual wheel ground rates (right, left) [rad/s]."""
        return np.array(self.state[3:5])

    @property
    def pulse_rates(self) -> np.ndarray:
        """Pulse rates the MCU currently issues (right, left) [rad/s]."""
        return np.array(self._pulse)

    @property
    def step_counts(self) -> np.ndarray:
        """Step pulses issued so far (right, left), microsteps included (int64)."""
        return np.array([math.floor(s) for s in self._steps], dtype=np.int64)

    def measured_pose(self) -> np.ndarray:
        """Pose with Gaussian measurement noise (what the odometry reports)."""
        p = self.params
        noise = self.rng.normal(0.0, 1.0, 3) * (p.position_noise_m, p.position_noise_m,
                                                p.heading_noise_rad)
        pose = self.pose + noise
        pose[2] = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
        return pose

    def gyro_rate(self) -> float:
        """Yaw rate as the rate gyro reports it (noise and bias) [rad/s]."""
        p = self.params
        return float(self.twist[1] + p.gyro_bias_rps + p.gyro_noise_rps * self.rng.normal())
