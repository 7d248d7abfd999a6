"""Nonlinear model-predictive controller (NPC) on the nominal unicycle kinematics.

The peer of METHOD.md section 7: same horizon, same input bounds, same measurements (the
odometry pose), solved by a gradient-based optimiser rather than a grid of guesses.

Model (Euler, step dt = the control period): x_{k+1} = x_k + dt v_k cos phi_k,
y_{k+1} = y_k + dt v_k sin phi_k, phi_{k+1} = phi_k + dt w_k; decision variables
v_0..v_{H-1}, w_0..w_{H-1}. Cost::

    J = W_p sum_k c_k |P_k - r_k|^2 + W_dv sum_k (v_k - v_{k-1})^2 + W_dw sum_k (w_k - w_{k-1})^2
        + W_v sum_k v_k^2 + W_w sum_k w_k^2

with P_k the point a distance d_p ahead of the axle, r_k = ref[k], c_H the terminal factor
and (v_{-1}, w_{-1}) the previous command. The exact gradient comes from a vectorised
adjoint (reverse cumulative sums), and L-BFGS-B handles the bounds |v| <= v_max,
|w| <= w_max (tightened by the wheel-speed limit), plus the acceleration limits on the
first move. Each step is warm-started with the previous solution shifted by one.

Why the offset point and not the axle point: over the horizon of the evaluation (10 steps
of 20 ms) the axle point of a unicycle cannot move sideways at all, so an axle-point cost
is nearly flat in w and needs a heading reference to be well posed; the offset point is
fully actuated (its velocity is M(phi)[v, w] with M invertible for d_p > 0), which gives a
well-conditioned problem on a short horizon, and it is the very point the fuzzy
predictive controllers track, so the comparison is on equal terms.

Pure numpy/scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from chaos_patrol.config import ConfigError, param
from chaos_patrol.control.base import Limits, limit_command


@dataclass(frozen=True)
class NPCConfig:
    """Tunables of the nonlinear MPC peer."""

    horizon_steps: int = param(10, 'prediction horizon H [control periods]', low=1, high=200)
    offset_m: float = param(0.1, 'distance d_p of the tracked point ahead of the axle [m]',
                            low=0.005, high=2.0)
    position_weight: float = param(1e4, 'W_p, weight of the squared position error '
                                   '[1/m^2]', low=0.0, high=1e9)
    terminal_factor: float = param(2.0, 'c_H, extra factor on the last position error',
                                   low=0.0, high=1e3)
    rate_weight_v: float = param(10.0, 'W_dv, weight of (v_k - v_{k-1})^2 [s^2/m^2]',
                                 low=0.0, high=1e9)
    rate_weight_w: float = param(0.5, 'W_dw, weight of (w_k - w_{k-1})^2 [s^2/rad^2]',
                                 low=0.0, high=1e9)
    effort_weight_v: float = param(0.0, 'W_v, weight of v_k^2 [s^2/m^2]', low=0.0, high=1e9)
    effort_weight_w: float = param(0.01, 'W_w, weight of w_k^2 [s^2/rad^2]', low=0.0,
                                   high=1e9)
    max_iterations: int = param(20, 'largest number of L-BFGS-B iterations per step',
                                low=1, high=10000)
    gradient_tolerance: float = param(1e-6, 'projected-gradient tolerance of L-BFGS-B',
                                      low=1e-15, high=1.0)
    nominal_period_s: float = param(0.02, 'control period assumed when a step gets no valid '
                                    'dt [s]', low=1e-4, high=1.0)

    def __post_init__(self):
        for name in ('position_weight', 'terminal_factor', 'rate_weight_v', 'rate_weight_w',
                     'effort_weight_v', 'effort_weight_w', 'gradient_tolerance',
                     'nominal_period_s', 'offset_m'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ConfigError(f'{name}: expected a finite number, got {value!r}')
        if self.position_weight == 0.0:
            raise ConfigError('position_weight: must be > 0 (nothing to track otherwise)')


def rollout(state0: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Euler rollout of the unicycle: x, y, phi at k = 0..H (each shape (H+1,))."""
    phi = state0[2] + dt * np.concatenate(([0.0], np.cumsum(w)))
    x = state0[0] + dt * np.concatenate(([0.0], np.cumsum(v * np.cos(phi[:-1]))))
    y = state0[1] + dt * np.concatenate(([0.0], np.cumsum(v * np.sin(phi[:-1]))))
    return x, y, phi


class NonlinearMPC:
    """Nonlinear MPC of the offset point on the nominal unicycle model (name ``'npc'``).

    Parameters
    ----------
    config : NPCConfig
    limits : Limits
    """

    def __init__(self, config: NPCConfig | None = None, limits: Limits | None = None):
        self.config = config if config is not None else NPCConfig()
        self.limits = limits if limits is not None else Limits()
        self.name = 'npc'
        lim = self.limits
        self.v_bound = min(lim.v_max_mps, lim.wheel_speed_max_mps)
        self.w_bound = min(lim.w_max_rps, lim.wheel_speed_max_mps / lim.half_track_m)
        H = self.config.horizon_steps
        self._weights = np.ones(H)
        self._weights[-1] = self.config.terminal_factor
        self.reset()

    def reset(self) -> None:
        """Forget all internal state (start of a run)."""
        H = self.config.horizon_steps
        self._u = np.zeros(2 * H)
        self._prev_cmd = np.zeros(2)
        self._pose = None
        self._last_ref = None
        self._dt = self.config.nominal_period_s
        self.last_cost = math.nan
        self.last_iterations = 0

    def _cost(self, u: np.ndarray, state0: np.ndarray, ref: np.ndarray, dt: float
              ) -> tuple[float, np.ndarray]:
        """Cost J and its exact gradient (adjoint) for inputs u = [v_0..v_{H-1}, w_0..]."""
        cfg = self.config
        H = cfg.horizon_steps
        v, w = u[:H], u[H:]
        x, y, phi = rollout(state0, v, w, dt)
        d = cfg.offset_m
        c, s = np.cos(phi[1:]), np.sin(phi[1:])
        ex = x[1:] + d * c - ref[:, 0]
        ey = y[1:] + d * s - ref[:, 1]
        wp = cfg.position_weight * self._weights
        J = float(np.sum(wp * (ex * ex + ey * ey)))
        gx = 2.0 * wp * ex                       # dJ/dx_k, k = 1..H
        gy = 2.0 * wp * ey
        gphi = d * (-s * gx + c * gy)
        lam_x = np.cumsum(gx[::-1])[::-1]        # lambda_x[k], k = 1..H
        lam_y = np.cumsum(gy[::-1])[::-1]
        c0, s0 = np.cos(phi[:-1]), np.sin(phi[:-1])
        grad_v = dt * (c0 * lam_x + s0 * lam_y)
        # lambda_phi[k] = gphi[k] + lambda_phi[k+1] + dt v_k (-sin phi_k lx[k+1] + cos lx..)
        coupling = dt * v[1:] * (-s0[1:] * lam_x[1:] + c0[1:] * lam_y[1:])  # m = 1..H-1
        terms = gphi.copy()
        terms[:-1] += coupling
        lam_phi = np.cumsum(terms[::-1])[::-1]   # k = 1..H
        grad_w = dt * lam_phi
        # input rate and magnitude terms
        prev = self._prev_cmd
        dv = np.diff(np.concatenate(([prev[0]], v)))
        dw = np.diff(np.concatenate(([prev[1]], w)))
        J += cfg.rate_weight_v * float(dv @ dv) + cfg.rate_weight_w * float(dw @ dw)
        J += cfg.effort_weight_v * float(v @ v) + cfg.effort_weight_w * float(w @ w)
        gdv = 2.0 * cfg.rate_weight_v * dv
        gdw = 2.0 * cfg.rate_weight_w * dw
        grad_v = grad_v + gdv - np.concatenate((gdv[1:], [0.0])) + 2 * cfg.effort_weight_v * v
        grad_w = grad_w + gdw - np.concatenate((gdw[1:], [0.0])) + 2 * cfg.effort_weight_w * w
        return J, np.concatenate((grad_v, grad_w))

    def _sanitize_ref(self, ref, fallback: np.ndarray) -> np.ndarray:
        H = self.config.horizon_steps
        ref = np.asarray(ref, dtype=float)
        if ref.ndim == 1:
            ref = ref.reshape(1, -1)
        if ref.ndim != 2 or ref.shape[1] != 2 or ref.shape[0] < 1:
            raise ValueError(f'ref must have shape (H+1, 2), got {ref.shape}')
        out = np.empty((H + 1, 2))
        m = min(H + 1, ref.shape[0])
        out[:m] = ref[:m]
        out[m:] = ref[m - 1]
        good = np.isfinite(out).all(axis=1)
        if not good.all():
            last = self._last_ref if self._last_ref is not None else fallback
            for k in range(H + 1):
                if good[k]:
                    last = out[k]
                else:
                    out[k] = last
        self._last_ref = out[0].copy()
        return out

    def step(self, pose, ref, dt: float) -> np.ndarray:
        """Return the limited command [v, w] (see :class:`~chaos_patrol.control.base.
        TrackingController`). A non-finite pose is replaced by the model's prediction from
        the last pose and command."""
        cfg = self.config
        H = cfg.horizon_steps
        if isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0:
            self._dt = float(dt)
        dt = self._dt
        pose = np.asarray(pose, dtype=float).reshape(-1)
        if pose.shape == (3,) and np.isfinite(pose).all():
            state = pose.copy()
        elif self._pose is not None:
            p = self._pose
            v, w = self._prev_cmd
            state = np.array([p[0] + dt * v * math.cos(p[2]), p[1] + dt * v * math.sin(p[2]),
                              p[2] + dt * w])
        else:
            return self._finish(np.zeros(2), dt)
        self._pose = state
        d = cfg.offset_m
        point = state[:2] + d * np.array([math.cos(state[2]), math.sin(state[2])])
        ref = self._sanitize_ref(ref, point)[1:]
        u0 = np.concatenate((self._u[1:H], self._u[H - 1:H], self._u[H + 1:], self._u[-1:]))
        lim = self.limits
        dv, dw = lim.a_max_mps2 * dt, lim.alpha_max_rps2 * dt
        prev = self._prev_cmd
        bounds = [(-self.v_bound, self.v_bound)] * H + [(-self.w_bound, self.w_bound)] * H
        bounds[0] = (max(-self.v_bound, prev[0] - dv), min(self.v_bound, prev[0] + dv))
        bounds[H] = (max(-self.w_bound, prev[1] - dw), min(self.w_bound, prev[1] + dw))
        lo = np.array([b[0] for b in bounds])
        hi = np.array([b[1] for b in bounds])
        u0 = np.clip(u0, lo, hi)
        res = minimize(self._cost, u0, args=(state, ref, dt), jac=True, method='L-BFGS-B',
                       bounds=bounds, options={'maxiter': cfg.max_iterations,
                                               'gtol': cfg.gradient_tolerance,
                                               'ftol': 1e-15})
        u = res.x if np.isfinite(res.x).all() else u0
        self._u = u
        self.last_cost = float(res.fun)
        self.last_iterations = int(res.nit)
        return self._finish(np.array([u[0], u[H]]), dt)

    def _finish(self, cmd: np.ndarray, dt: float) -> np.ndarray:
        out = limit_command(cmd, self._prev_cmd, self.limits, dt)
        self._prev_cmd = out
        return out
