"""What every tracking controller shares: the interface, velocity limits and reference geometry.

A controller maps the measured pose and the reference preview to a velocity command::

    cmd = controller.step(pose, ref, dt)    # pose (3,) [x, y, phi]; ref (H+1, 2); cmd (2,) [v, w]

``ref[k]`` is the reference point at time ``t + k * dt`` (``ref[0]`` is the present). The node
and the headless evaluation apply :func:`limit_command` to whatever the controller returns, so
every controller meets the same limits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from chaos_patrol.config import param


@dataclass(frozen=True)
class Limits:
    """Velocity and acceleration limits of the commanded twist."""

    v_max_mps: float = param(0.3, 'largest |linear velocity| commanded [m/s]',
                             low=0.0, high=5.0)
    w_max_rps: float = param(2.0, 'largest |angular velocity| commanded [rad/s]',
                             low=0.0, high=20.0)
    a_max_mps2: float = param(0.6, 'largest |linear acceleration| commanded [m/s^2]',
                              low=0.01, high=20.0)
    alpha_max_rps2: float = param(4.0, 'largest |angular acceleration| commanded [rad/s^2]',
                                  low=0.01, high=100.0)
    wheel_speed_max_mps: float = param(0.4, 'largest wheel rim speed |v +- w*l| [m/s]',
                                       low=0.01, high=10.0)
    half_track_m: float = param(0.09, 'half the wheel separation l, used for the wheel-speed '
                                'limit [m]', low=0.01, high=2.0)


def limit_command(cmd, prev, limits: Limits, dt: float) -> np.ndarray:
    """Limit a command [v, w] in magnitude, wheel speed and rate of change.

    The result meets every limit at once: |v| <= ``v_max_mps``, |w| <= ``w_max_rps``,
    |v| + |w| l <= ``wheel_speed_max_mps`` and, from ``prev``, |dv| <= ``a_max_mps2`` dt,
    |dw| <= ``alpha_max_rps2`` dt. The desired command is first brought inside the magnitude
    limits (scaling v and w together keeps its curvature); that point is returned if the rate
    limits allow it. Otherwise the result is the point of the feasible set (a convex polygon:
    the rate box around ``prev`` cut by the magnitude limits) nearest to it in rim-speed
    units (v, w l). Where the rate box alone is binding this is the plain rate clip.

    Non-finite components become 0 (then the rate limit applies from ``prev``); a non-finite
    or negative ``dt`` holds ``prev``. A ``prev`` outside the magnitude limits (limits lowered
    at runtime) is first brought inside them: the magnitude limits win over the rate limits.

    Parameters
    ----------
    cmd, prev : array_like, shape (2,)
        Desired command and the previous limited command [m/s, rad/s].
    dt
        Time since the previous command [s].
    """
    pv, pw = _inside_magnitude(_finite_or_zero(prev[0]), _finite_or_zero(prev[1]), limits)
    v, w = _inside_magnitude(_finite_or_zero(cmd[0]), _finite_or_zero(cmd[1]), limits)
    dt = dt if isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0 else 0.0
    dv = limits.a_max_mps2 * dt
    dw = limits.alpha_max_rps2 * dt
    v_lo, v_hi = max(pv - dv, -limits.v_max_mps), min(pv + dv, limits.v_max_mps)
    w_lo, w_hi = max(pw - dw, -limits.w_max_rps), min(pw + dw, limits.w_max_rps)
    if v_lo <= v <= v_hi and w_lo <= w <= w_hi:
        return np.array([v, w])
    l_track, rim_max = limits.half_track_m, limits.wheel_speed_max_mps
    cv, cw = min(max(v, v_lo), v_hi), min(max(w, w_lo), w_hi)
    if abs(cv) + abs(cw) * l_track <= rim_max:
        return np.array([cv, cw])
    # nearest point of the rate box cut by the wheel-speed diamond, in (v, w l)
    box = [(v_lo, w_lo * l_track), (v_hi, w_lo * l_track), (v_hi, w_hi * l_track),
           (v_lo, w_hi * l_track)]
    polygon = _cut_by_diamond(box, rim_max)
    a, b = _nearest_on_boundary(polygon, v, w * l_track)
    return np.array(_inside_magnitude(a, b / l_track, limits))     # rounding only


def _finite_or_zero(x) -> float:
    x = float(x)
    return x if math.isfinite(x) else 0.0


def _inside_magnitude(v: float, w: float, limits: Limits) -> tuple[float, float]:
    """Clip to the v and w bounds, then scale both into the wheel-speed diamond."""
    v = min(max(v, -limits.v_max_mps), limits.v_max_mps)
    w = min(max(w, -limits.w_max_rps), limits.w_max_rps)
    rim = abs(v) + abs(w) * limits.half_track_m
    if rim > limits.wheel_speed_max_mps:
        scale = limits.wheel_speed_max_mps / rim
        v, w = v * scale, w * scale
        # the product may round one ulp over the limit
        while abs(v) + abs(w) * limits.half_track_m > limits.wheel_speed_max_mps:
            v = math.nextafter(v, 0.0)
            w = math.nextafter(w, 0.0)
    return v, w


def _cut_by_diamond(polygon: list, rim_max: float) -> list:
    """Clip a convex polygon [(a, b), ...] to |a| + |b| <= rim_max (Sutherland-Hodgman)."""
    for sa, sb in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
        out = []
        n = len(polygon)
        for k in range(n):
            p, q = polygon[k], polygon[(k + 1) % n]
            fp = sa * p[0] + sb * p[1] - rim_max
            fq = sa * q[0] + sb * q[1] - rim_max
            if fp <= 0.0:
                out.append(p)
            if (fp < 0.0 < fq) or (fq < 0.0 < fp):
                s = fp / (fp - fq)
                out.append((p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1])))
        polygon = out
    return polygon


def _nearest_on_boundary(polygon: list, a: float, b: float) -> tuple[float, float]:
    """The point of the polygon's boundary nearest to (a, b)."""
    best, best_d = polygon[0], math.inf
    n = len(polygon)
    for k in range(n):
        p, q = polygon[k], polygon[(k + 1) % n]
        ea, eb = q[0] - p[0], q[1] - p[1]
        ee = ea * ea + eb * eb
        s = 0.0 if ee == 0.0 else min(1.0, max(0.0, ((a - p[0]) * ea + (b - p[1]) * eb) / ee))
        ca, cb = p[0] + s * ea, p[1] + s * eb
        d = (ca - a) ** 2 + (cb - b) ** 2
        if d < best_d:
            best, best_d = (ca, cb), d
    return best


class TrackingController(Protocol):
    """The interface shared by every controller of the package."""

    name: str

    def reset(self) -> None:
        """Forget all internal state (start of a run)."""

    def step(self, pose: np.ndarray, ref: np.ndarray, dt: float) -> np.ndarray:
        """Return [v, w] for the measured ``pose`` (3,) and the reference ``ref`` (H+1, 2)."""


def wrap_angle(a):
    """Wrap an angle (or array of angles) to (-pi, pi]."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def reference_motion(ref: np.ndarray, dt: float, heading_hint: float = 0.0,
                     min_speed: float = 1e-3) -> tuple[float, float, float]:
    """Reference heading, speed and turn rate at ``ref[0]`` from the preview.

    Central/forward differences on the preview; when the reference (nearly) stands still the
    heading is ``heading_hint`` and the turn rate 0.

    Returns
    -------
    heading [rad], speed [m/s], turn rate [rad/s]
    """
    if len(ref) < 3:
        return heading_hint, 0.0, 0.0
    v0 = (ref[1] - ref[0]) / dt
    v1 = (ref[2] - ref[1]) / dt
    s0 = float(np.hypot(*v0))
    s1 = float(np.hypot(*v1))
    if s0 < min_speed:
        return heading_hint, s0, 0.0
    h0 = math.atan2(v0[1], v0[0])
    if s1 < min_speed:
        return h0, s0, 0.0
    h1 = math.atan2(v1[1], v1[0])
    return h0, s0, float(wrap_angle(h1 - h0)) / dt


class PreviewSanitizer:
    """Fit a reference preview to ``n`` rows and hold non-finite rows from the last finite one.

    Controllers keep one of these so a NaN in the reference never reaches their state: a
    missing row repeats the last finite row seen (or ``fallback`` before any).
    """

    def __init__(self, n: int):
        self.n = n
        self.last: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the last finite row."""
        self.last = None

    def __call__(self, ref, fallback: np.ndarray) -> np.ndarray:
        """Return the sanitised preview, shape (n, 2)."""
        ref = np.asarray(ref, dtype=float)
        if ref.shape == (self.n, 2) and np.isfinite(ref).all():
            self.last = ref[0].copy()
            return ref
        if ref.ndim == 1:
            ref = ref.reshape(1, -1)
        if ref.ndim != 2 or ref.shape[1] != 2 or ref.shape[0] < 1:
            raise ValueError(f'ref must have shape (H+1, 2), got {ref.shape}')
        out = np.empty((self.n, 2))
        m = min(self.n, ref.shape[0])
        out[:m] = ref[:m]
        out[m:] = ref[m - 1]
        good = np.isfinite(out).all(axis=1)
        if not good.all():
            last = self.last if self.last is not None else fallback
            for k in range(self.n):
                if good[k]:
                    last = out[k]
                else:
                    out[k] = last
        self.last = out[0].copy()
        return out


def lead_reference(ref: np.ndarray, offset_m: float, heading: float,
                   min_step_m: float = 1e-4) -> np.ndarray:
    """Reference for a point ``offset_m`` ahead of the axle, so that the axle tracks ``ref``.

    Each preview point is moved ``offset_m`` along the path's direction of travel there (the
    offset-point controllers of METHOD.md section 6 steer P; without this shift the axle would
    trail the path by ``offset_m``). Where the path stands still the last direction is kept,
    and before any motion the robot's ``heading``.

    Parameters
    ----------
    ref : ndarray, shape (n, 2)
        Finite reference points [m].
    """
    steps = np.diff(ref, axis=0)
    length = np.hypot(steps[:, 0], steps[:, 1])
    direction = np.empty_like(ref)
    last = np.array([math.cos(heading), math.sin(heading)])
    moving = length > min_step_m
    for k in range(len(ref)):
        if k < len(steps) and moving[k]:
            last = steps[k] / length[k]
        direction[k] = last
    return ref + offset_m * direction


class StepResult(NamedTuple):
    """One step of :class:`SafeController`."""

    command: np.ndarray      # (2,) the limited command actually sent [m/s, rad/s]
    raw: np.ndarray          # (2,) what the controller returned (NaN if it did not run)
    problem: str | None      # why the robot is stopped, or None
    step_time_s: float       # wall time of controller.step (NaN if it did not run)


class SafeController:
    """Run a controller the same way in the node and in the headless loop.

    Whatever happens, the command is finite and limited: a known input problem (stale or
    non-finite pose or reference), a controller exception or a non-finite controller output
    gives a zero command, and the controller is reset when a new problem begins.
    """

    def __init__(self, controller: TrackingController, limits: Limits):
        self.controller = controller
        self.limits = limits
        self.prev = np.zeros(2)
        self.problem: str | None = None

    def step(self, pose, ref, dt: float, problem: str | None = None) -> StepResult:
        """One control step; ``problem`` is an input problem the caller already found."""
        raw = np.full(2, np.nan)
        step_time = math.nan
        if problem is None and not np.all(np.isfinite(pose)):
            problem = 'measurement not finite'
        if problem is None:
            t0 = time.perf_counter()
            try:
                raw = np.asarray(self.controller.step(pose, ref, dt), dtype=float).reshape(2)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
                problem = f'controller error: {exc}'
            step_time = time.perf_counter() - t0
            if problem is None and not np.all(np.isfinite(raw)):
                problem = 'controller output not finite'
        if problem is None:
            cmd = limit_command(raw, self.prev, self.limits, dt)
        else:
            cmd = np.zeros(2)
            if problem != self.problem:
                self.controller.reset()
        self.problem = problem
        self.prev = cmd
        return StepResult(cmd, raw, problem, step_time)
