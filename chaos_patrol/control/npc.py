"""Nonlinear model-predictive controller (NPC) on the nominal unicycle kinematics.

The peer of METHOD.md section 7: same horizon, same input bounds, same measurements (the
odometry pose), solved by a gradient-based optimiser rather than a grid of guesses.

Model (Euler, step dt = the control period): x_{k+1} = x_k + dt v_k cos phi_k,
y_{k+1} = y_k + dt v_k sin phi_k, phi_{k+1} = phi_k + dt w_k. The decision variables are the
input increments dv_k = v_k - v_{k-1}, dw_k = w_k - w_{k-1} (k = 0..H-1, with (v_{-1},
w_{-1}) the previous command), boxed by the acceleration limits |dv_k| <= a_max dt,
|dw_k| <= alpha_max dt, so every plan is feasible for the rate limits the command goes
through. Cost::

    J = W_p sum_k c_k |P_k - r_k|^2 + W_dv sum_k dv_k^2 + W_dw sum_k dw_k^2
        + W_v sum_k v_k^2 + W_w sum_k w_k^2 + W_b sum_k (relu(|v_k| - v_b)^2 + relu(|w_k| - w_b)^2)

with P_k the point a distance d_p ahead of the axle, r_k = ref[k] and c_H the terminal factor.
The velocity bounds v_b = v_max, w_b = w_max (tightened by the wheel-speed limit) enter as a
stiff exterior penalty W_b (the box belongs to the increments) and the applied command is
clipped to them by :func:`limit_command`. The exact gradient comes from a vectorised adjoint
(reverse cumulative sums) and a bounded quasi-Newton/Newton solver of
scipy.optimize.minimize solves the box-constrained problem, warm-started with the previous
plan shifted by one step.

Solver choice: TNC (truncated Newton with bounds) by default. L-BFGS-B reaches the same
optimum (``test/test_npc.py`` runs both), but scipy's L-BFGS-B calls OpenBLAS at every
iteration, and with OpenBLAS threads on a loaded 2-core machine that cost ~60 ms per control
step against ~5 ms for TNC (with ``OPENBLAS_NUM_THREADS=1`` both take a few ms).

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
from chaos_patrol.control.base import Limits, PreviewSanitizer, lead_reference, limit_command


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
    bound_weight: float = param(1e6, 'W_b, exterior penalty on exceeding the velocity '
                                'bounds', low=0.0, high=1e12)
    solver: str = param('TNC', 'bounded optimiser of scipy.optimize.minimize '
                        '(truncated Newton or L-BFGS-B)', choices=('TNC', 'L-BFGS-B'))
    max_iterations: int = param(20, 'largest number of solver iterations per step',
                                low=1, high=10000)
    gradient_tolerance: float = param(1e-3, 'projected-gradient tolerance of the solver',
                                      low=1e-15, high=1.0)
    nominal_period_s: float = param(0.02, 'control period assumed when a step gets no valid '
                                    'dt [s]', low=1e-4, high=1.0)

    def __post_init__(self):
        for name in ('position_weight', 'terminal_factor', 'rate_weight_v', 'rate_weight_w',
                     'effort_weight_v', 'effort_weight_w', 'bound_weight', 'gradient_tolerance',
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
        self._pos_weights = np.full(H, self.config.position_weight)
        self._pos_weights[-1] *= self.config.terminal_factor
        self._pos_weights_list = self._pos_weights.tolist()
        self.reset()

    def reset(self) -> None:
        """Forget all internal state (start of a run)."""
        H = self.config.horizon_steps
        self._u = np.zeros(2 * H)
        self._prev_cmd = np.zeros(2)
        self._pose = None
        self._preview = PreviewSanitizer(self.config.horizon_steps + 1)
        self._dt = self.config.nominal_period_s
        self.last_cost = math.nan
        self.last_iterations = 0

    def _cost(self, z: np.ndarray, state0: np.ndarray, ref: np.ndarray, dt: float
              ) -> tuple[float, np.ndarray]:
        """Cost J and its exact gradient (adjoint) for increments z = [dv_0.., dw_0..].

        Scalar loops over the horizon: with H ~ 10 a numpy version spends its time in the
        overhead of ~60 calls on 10-element arrays, and the solver evaluates this some 30
        times per control step. The same sums as the vectorised adjoint, in the same order
        of the cumulative sums.
        """
        cfg = self.config
        H = cfg.horizon_steps
        d = cfg.offset_m
        zl = z.tolist()
        rx, ry = ref[:, 0].tolist(), ref[:, 1].tolist()
        wp = self._pos_weights_list
        cos, sin = math.cos, math.sin
        x, y, phi0 = (float(a) for a in state0)
        v_k, w_k = float(self._prev_cmd[0]), float(self._prev_cmd[1])
        v, w = [0.0] * H, [0.0] * H
        c, s = [0.0] * (H + 1), [0.0] * (H + 1)
        gx, gy = [0.0] * H, [0.0] * H
        c[0], s[0] = cos(phi0), sin(phi0)
        acc_w = 0.0
        J = 0.0
        for k in range(H):
            v_k += zl[k]
            w_k += zl[H + k]
            v[k], w[k] = v_k, w_k
            x += dt * v_k * c[k]
            y += dt * v_k * s[k]
            acc_w += w_k
            phi = phi0 + dt * acc_w
            ck, sk = cos(phi), sin(phi)
            c[k + 1], s[k + 1] = ck, sk
            ex = x + d * ck - rx[k]
            ey = y + d * sk - ry[k]
            J += wp[k] * (ex * ex + ey * ey)
            gx[k] = 2.0 * wp[k] * ex
            gy[k] = 2.0 * wp[k] * ey
        wdv, wdw = cfg.rate_weight_v, cfg.rate_weight_w
        wv, ww, wb = cfg.effort_weight_v, cfg.effort_weight_w, cfg.bound_weight
        vb, wbnd = self.v_bound, self.w_bound
        rates_v = rates_w = effort_v = effort_w = bound = 0.0
        grad = [0.0] * (2 * H)
        lam_x = lam_y = 0.0            # lambda[k + 1]
        term_sum = 0.0                 # sum of the phi terms from k + 1 on
        sum_v = sum_w = 0.0            # reverse cumulative sums of dJ/dv_k, dJ/dw_k
        for k in range(H - 1, -1, -1):
            # phi term of step k + 1 (uses lambda[k + 2], i.e. before adding g[k])
            term = d * (-s[k + 1] * gx[k] + c[k + 1] * gy[k])
            if k < H - 1:
                term += dt * v[k + 1] * (-s[k + 1] * lam_x + c[k + 1] * lam_y)
            lam_x += gx[k]
            lam_y += gy[k]
            term_sum += term
            gv = dt * (c[k] * lam_x + s[k] * lam_y) + 2.0 * wv * v[k]
            gw = dt * term_sum + 2.0 * ww * w[k]
            if wb > 0.0:
                over_v = abs(v[k]) - vb
                over_w = abs(w[k]) - wbnd
                if over_v > 0.0:
                    bound += over_v * over_v
                    gv += 2.0 * wb * over_v * math.copysign(1.0, v[k])
                if over_w > 0.0:
                    bound += over_w * over_w
                    gw += 2.0 * wb * over_w * math.copysign(1.0, w[k])
            sum_v += gv
            sum_w += gw
            dv, dw = zl[k], zl[H + k]
            grad[k] = sum_v + 2.0 * wdv * dv
            grad[H + k] = sum_w + 2.0 * wdw * dw
            rates_v += dv * dv
            rates_w += dw * dw
            effort_v += v[k] * v[k]
            effort_w += w[k] * w[k]
        J += wdv * rates_v + wdw * rates_w + wv * effort_v + ww * effort_w + wb * bound
        return J, np.array(grad)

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
        ref = lead_reference(self._preview(ref, point), d, float(state[2]))[1:]
        # warm start: the previous plan shifted by one, as increments from the last command
        plan = np.concatenate((self._u[1:H], self._u[H - 1:H], self._u[H + 1:],
                               self._u[-1:]))
        prev = self._prev_cmd
        lim = self.limits
        step_v, step_w = lim.a_max_mps2 * dt, lim.alpha_max_rps2 * dt
        z0 = np.concatenate((np.diff(plan[:H], prepend=prev[0]),
                             np.diff(plan[H:], prepend=prev[1])))
        hi = np.concatenate((np.full(H, step_v), np.full(H, step_w)))
        z0 = np.clip(z0, -hi, hi)
        if cfg.solver == 'TNC':
            options = {'maxfun': 2 * cfg.max_iterations, 'gtol': cfg.gradient_tolerance}
        else:
            options = {'maxiter': cfg.max_iterations, 'gtol': cfg.gradient_tolerance,
                       'ftol': 1e-15}
        res = minimize(self._cost, z0, args=(state, ref, dt), jac=True, method=cfg.solver,
                       bounds=list(zip(-hi, hi)), options=options)
        z = res.x if np.isfinite(res.x).all() else z0
        u = np.concatenate((prev[0] + np.cumsum(z[:H]), prev[1] + np.cumsum(z[H:])))
        self._u = u
        self.last_cost = float(res.fun)
        self.last_iterations = int(res.nit)
        return self._finish(np.array([u[0], u[H]]), dt)

    def _finish(self, cmd: np.ndarray, dt: float) -> np.ndarray:
        out = limit_command(cmd, self._prev_cmd, self.limits, dt)
        self._prev_cmd = out
        return out
