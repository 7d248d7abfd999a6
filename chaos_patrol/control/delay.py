"""Prediction of the measured pose over the loop delay (a Smith predictor for a unicycle).

A command sent at t reaches the wheels after the transport delay and the motor lag; the
fractional model of METHOD.md section 4 has no delay term, so a controller that steers the
measured pose corrects what the delay hides one delay late. With the loop's delay D modelled
as a dead time, the robot's velocity at s is the command of s - D, so

    pose(t + D) = pose(t) + integral over [t - D, t) of the commands already sent,

which the controller knows. :class:`LoopDelayPredictor` keeps those commands and integrates
the unicycle exactly along them (arcs); the controller then steers the predicted pose towards
the reference of t + D.

The delay of a real robot is not known exactly (motor lag, load, a different base):
:class:`LoopDelayEstimator` estimates it online from the measured heading. For each candidate
delay d (a whole number of periods up to a bound) the heading change measured over the last
``window`` periods is regressed on the turn and the distance the commands of d earlier ask for,
[sum w h, sum v h] (a gain per regressor: a mismatched track or a weak wheel scale and bias the
turn, they do not shift it in time); the estimate is the d of least residual with forgetting,
refined between periods by a parabola through the three costs around it. While the commands
do not change (a circle) every candidate explains the heading alike and the estimate stays at
the configured prior; it moves only when one candidate is clearly better (the prior's
residual exceeds it by more than ``contrast`` = 0.5 of its own: below two thirds of the
prior's). In closed loop with noisy headings the residuals are flat and
their minimum biased (the commands react to the noise): there a weaker threshold (0.1) made
the estimate settle 0.13-0.16 s against a true 0.09 s and cost 30 % of tracking error, so
the estimate keeps the prior unless the evidence is strong.

A weak wheel or a mismatched wheel radius or track makes the robot drive other velocities
than the commanded ones, and a prediction along the commands is then off by that bias over D
(the controller steers a pose the robot will not reach). :class:`DeliveredMotionFit` fits
the map from the commands to the delivered velocities, ``[v_d, w_d] = A [v, w]``, online
from the measured poses (the distance along the heading and the heading change over a
window, against the commands one delay earlier), shrunk towards A = I, and the predictor
integrates ``A [v, w]``: what the robot delivers.

Pure numpy; no ROS.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class LoopDelayPredictor:
    """Pose at t + D from the pose at t and the commands of the last D seconds.

    Parameters
    ----------
    delay_s : float
        The loop delay D (transport delay plus motor lag) [s]; 0 predicts nothing.
    max_s : float
        The largest delay ``delay_s`` may be set to later: commands are kept that long.

    Use: :meth:`predict` with the measured pose at t, then :meth:`push` with the command sent
    at t and the period it is held.
    """

    def __init__(self, delay_s: float, max_s: float = 0.0):
        self.max_s = self._check('max_s', max_s)
        self.delay_s = delay_s
        self._sent: deque = deque()           # (held for [s], v [m/s], w [rad/s]), oldest first
        self._held = 0.0
        #: The delivered velocities per commanded ones, [v_d, w_d] = gain @ [v, w]
        #: (:class:`DeliveredMotionFit`); the identity predicts along the commands.
        self.gain = np.eye(2)

    @staticmethod
    def _check(name: str, value: float) -> float:
        value = float(value)
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f'{name}: expected a finite delay >= 0 s, got {value!r}')
        return value

    @property
    def delay_s(self) -> float:
        """The delay D predicted over [s]; it may change between steps (up to ``max_s``)."""
        return self._delay_s

    @delay_s.setter
    def delay_s(self, value: float) -> None:
        self._delay_s = self._check('delay_s', value)
        self.max_s = max(self.max_s, self._delay_s)

    def reset(self) -> None:
        """Forget the commands sent (the robot is assumed at rest)."""
        self._sent.clear()
        self._held = 0.0

    def push(self, cmd, period_s: float) -> None:
        """Record the command [v, w] sent now and held for ``period_s`` [s]."""
        if not (period_s > 0.0) or self.max_s == 0.0:
            return
        v, w = float(cmd[0]), float(cmd[1])
        if not (math.isfinite(v) and math.isfinite(w)):
            v = w = 0.0
        self._sent.append((float(period_s), v, w))
        self._held += period_s
        while self._sent and self._held - self._sent[0][0] >= self.max_s:
            self._held -= self._sent.popleft()[0]

    def predict(self, pose) -> np.ndarray:
        """The pose [x, y, phi] at t + D from the measured pose at t (3,)."""
        x, y, phi = (float(p) for p in pose)
        (a, b), (c, d) = self.gain.tolist()
        # only the newest D seconds of commands are still in flight
        skip = self._held - self.delay_s
        for held, v_cmd, w_cmd in self._sent:
            v = a * v_cmd + b * w_cmd
            w = c * v_cmd + d * w_cmd
            if skip > 0.0:
                cut = min(skip, held)
                held -= cut
                skip -= cut
                if held <= 0.0:
                    continue
            x, y, phi = unicycle_arc(x, y, phi, v, w, held)
        return np.array([x, y, phi])


class LoopDelayEstimator:
    """Online estimate of the loop delay from the commands and the measured heading.

    Parameters
    ----------
    prior_s : float
        The delay assumed until the data say otherwise [s].
    max_s : float
        The largest delay considered [s].
    period_s : float
        The control period [s] (the candidates are its multiples).
    window : int
        Periods over which heading changes are compared.
    memory_s : float
        Time constant of the exponential forgetting [s].
    contrast : float
        Fraction of its own residual by which the best candidate must beat the prior before
        the estimate leaves it.
    """

    def __init__(self, prior_s: float, max_s: float, period_s: float, window: int = 10,
                 memory_s: float = 6.0, contrast: float = 0.5):
        for name, value in (('prior_s', prior_s), ('max_s', max_s), ('period_s', period_s),
                            ('memory_s', memory_s)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name}: expected a finite value >= 0, got {value!r}')
        if not period_s > 0.0:
            raise ValueError(f'period_s: expected > 0, got {period_s!r}')
        self.prior_s = float(prior_s)
        self.period_s = float(period_s)
        self.n_candidates = int(math.floor(max(max_s, prior_s) / period_s + 1e-9)) + 1
        self.window = int(window)
        self.forget = math.exp(-period_s / memory_s) if memory_s > 0.0 else 0.0
        self.contrast = float(contrast)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the estimate is the prior."""
        n = self.window + self.n_candidates + 1
        self._turn = np.zeros(n)      # cumulative sum of w h of the commands, newest last
        self._dist = np.zeros(n)
        self._heading = []            # the last window + 1 measured headings (unwrapped)
        self._sxx = np.zeros((3, self.n_candidates))    # sums of x0 x0, x0 x1, x1 x1
        self._sxy = np.zeros((2, self.n_candidates))    # sums of x0 y, x1 y
        self._syy = 0.0
        self._pushed = 0
        self._end = len(self._turn) - 1 - np.arange(self.n_candidates)
        self.estimate_s = self.prior_s
        self.costs = np.zeros(self.n_candidates)

    def push(self, cmd, heading: float | None) -> float:
        """Take the heading measured now (None: missing) and the command sent now [v, w].

        Returns the delay estimate [s].
        """
        if heading is not None and math.isfinite(heading):
            if self._heading:
                last = self._heading[-1]
                heading = last + math.remainder(heading - last, 2.0 * math.pi)
            self._heading.append(float(heading))
            if len(self._heading) > self.window + 1:
                del self._heading[0]
        else:
            self._heading.clear()      # a gap: the window restarts
        if len(self._heading) == self.window + 1 and self._pushed >= len(self._turn):
            self._update(self._heading[-1] - self._heading[0])
        v, w = float(cmd[0]), float(cmd[1])
        if not (math.isfinite(v) and math.isfinite(w)):
            v = w = 0.0
        h = self.period_s
        self._turn[:-1] = self._turn[1:]
        self._turn[-1] = self._turn[-2] + w * h
        self._dist[:-1] = self._dist[1:]
        self._dist[-1] = self._dist[-2] + v * h
        self._pushed += 1
        return self.estimate_s

    def _update(self, measured: float) -> None:
        # the heading now minus window periods ago, against the commands sent over the
        # window periods ending d periods ago (index -1: the last command, sent one period ago)
        W, end = self.window, self._end
        turn = self._turn[end] - self._turn[end - W]
        dist = self._dist[end] - self._dist[end - W]
        lam = self.forget
        sxx, sxy = self._sxx, self._sxy
        sxx *= lam
        sxx[0] += turn * turn
        sxx[1] += turn * dist
        sxx[2] += dist * dist
        sxy *= lam
        sxy[0] += turn * measured
        sxy[1] += dist * measured
        self._syy = lam * self._syy + measured * measured
        # least squares per candidate, the 2 x 2 normal equations solved in closed form
        reg = 1e-9 + 1e-6 * (sxx[0] + sxx[2])
        a00, a01, a11 = sxx[0] + reg, sxx[1], sxx[2] + reg
        det = a00 * a11 - a01 * a01
        beta0 = (a11 * sxy[0] - a01 * sxy[1]) / det
        beta1 = (a00 * sxy[1] - a01 * sxy[0]) / det
        self.costs = self._syy - (beta0 * sxy[0] + beta1 * sxy[1])
        self._choose()

    def _choose(self) -> None:
        c = self.costs
        k = int(np.argmin(c))
        prior_k = min(int(round(self.prior_s / self.period_s)), self.n_candidates - 1)
        if c[prior_k] - c[k] <= self.contrast * c[k]:
            self.estimate_s = self.prior_s
            return
        offset = 0.0
        if 0 < k < len(c) - 1:
            curv = c[k - 1] - 2.0 * c[k] + c[k + 1]
            if curv > 0.0:
                offset = 0.5 * (c[k - 1] - c[k + 1]) / curv
        self.estimate_s = max(0.0, (k + offset) * self.period_s)


class DeliveredMotionFit:
    """Online fit of the velocities the commands deliver: ``[v_d, w_d] = A [v, w]``.

    Over the last ``window`` periods the measured distance along the heading (the chord of
    the positions, divided by sinc(dphi / 2) to give the arc) and the measured heading change
    dphi are regressed on the distance and the turn the commands of one delay earlier ask
    for, [sum v h, sum w h]: ``arc - sum v h = dv . x`` and ``dphi - sum w h = dw . x``, with
    exponential forgetting and a ridge of ``shrink`` times each regressor's excitation, so A
    stays at the identity until the data say otherwise, and where the commands excite only
    one direction (a circle: w / v constant) A is fitted along it only. ``A = I + [dv; dw]``.
    A weak right wheel of efficiency k on a track 2 l gives ``A = [[(1 + k)/2, l (k - 1)/2],
    [(k - 1)/(2 l), (1 + k)/2]]``; a wheel radius off by a factor r, ``A = r I``.

    Parameters
    ----------
    period_s : float
        The control period [s].
    max_delay_s : float
        The largest delay the commands are kept for [s].
    window : int
        Periods per measured increment.
    memory_s : float
        Time constant of the forgetting [s].
    shrink : float
        Ridge towards A = I, as a fraction of each regressor's excitation.
    """

    def __init__(self, period_s: float, max_delay_s: float, window: int = 25,
                 memory_s: float = 4.0, shrink: float = 0.01):
        for name, value in (('period_s', period_s), ('max_delay_s', max_delay_s),
                            ('memory_s', memory_s), ('shrink', shrink)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name}: expected a finite value >= 0, got {value!r}')
        if not period_s > 0.0:
            raise ValueError(f'period_s: expected > 0, got {period_s!r}')
        if int(window) < 1:
            raise ValueError(f'window: expected >= 1 period, got {window!r}')
        self.period_s = float(period_s)
        self.window = int(window)
        self.n_delays = int(math.floor(max_delay_s / period_s + 1e-9)) + 1
        self.forget = math.exp(-period_s / memory_s) if memory_s > 0.0 else 0.0
        self.shrink = float(shrink)
        self.reset()

    def reset(self) -> None:
        """Forget everything; A = I."""
        n = self.window + self.n_delays + 1
        self._dist = np.zeros(n)      # cumulative sums of v h and w h of the commands
        self._turn = np.zeros(n)
        self._poses: deque = deque(maxlen=self.window + 1)
        # forgotten sums of x0 x0, x0 x1, x1 x1, x0 r_v, x1 r_v, x0 r_w, x1 r_w
        self._sums = [0.0] * 7
        self._pushed = 0
        self.gain = np.eye(2)

    def push(self, cmd, pose, delay_s: float) -> np.ndarray:
        """Take the pose measured now (None or non-finite: missing), the delay estimate
        [s] and the command sent now [v, w]; returns A (2, 2)."""
        ok = pose is not None and len(pose) == 3 and all(map(math.isfinite, pose))
        if ok:
            x, y, phi = (float(p) for p in pose)
            if self._poses:
                last = self._poses[-1][2]
                phi = last + math.remainder(phi - last, 2.0 * math.pi)
            self._poses.append((x, y, phi))
        else:
            self._poses.clear()        # a gap: the window restarts
        if len(self._poses) == self.window + 1 and self._pushed >= len(self._turn):
            d = min(max(int(round(delay_s / self.period_s)), 0), self.n_delays - 1)
            self._update(d)
        v, w = float(cmd[0]), float(cmd[1])
        if not (math.isfinite(v) and math.isfinite(w)):
            v = w = 0.0
        h = self.period_s
        self._dist[:-1] = self._dist[1:]
        self._dist[-1] = self._dist[-2] + v * h
        self._turn[:-1] = self._turn[1:]
        self._turn[-1] = self._turn[-2] + w * h
        self._pushed += 1
        return self.gain

    def _update(self, d: int) -> None:
        # the commands of the window periods ending d periods ago (index -1: the last one)
        end = len(self._turn) - 1 - d
        start = end - self.window
        x0d = float(self._dist[end] - self._dist[start])
        x1d = float(self._turn[end] - self._turn[start])
        x0, y0, phi0 = self._poses[0]
        x1, y1, phi1 = self._poses[-1]
        dphi = phi1 - phi0
        mid = 0.5 * (phi0 + phi1)
        chord = (x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)
        half = 0.5 * dphi
        arc = chord * half / math.sin(half) if abs(half) > 1e-6 else chord
        rv, rw = arc - x0d, dphi - x1d          # what the commands did not explain
        # exponentially forgotten normal equations, solved in closed form (2 x 2)
        lam = self.forget
        s = self._sums
        s[0] = lam * s[0] + x0d * x0d
        s[1] = lam * s[1] + x0d * x1d
        s[2] = lam * s[2] + x1d * x1d
        s[3] = lam * s[3] + x0d * rv
        s[4] = lam * s[4] + x1d * rv
        s[5] = lam * s[5] + x0d * rw
        s[6] = lam * s[6] + x1d * rw
        a00 = s[0] * (1.0 + self.shrink) + 1e-12
        a11 = s[2] * (1.0 + self.shrink) + 1e-12
        a01 = s[1]
        det = a00 * a11 - a01 * a01
        if not (det > 0.0 and math.isfinite(det)):
            return
        dv0 = (a11 * s[3] - a01 * s[4]) / det
        dv1 = (a00 * s[4] - a01 * s[3]) / det
        dw0 = (a11 * s[5] - a01 * s[6]) / det
        dw1 = (a00 * s[6] - a01 * s[5]) / det
        gain = [[1.0 + dv0, dv1], [dw0, 1.0 + dw1]]
        if all(map(math.isfinite, (dv0, dv1, dw0, dw1))):
            self.gain = np.array(gain)


def unicycle_arc(x: float, y: float, phi: float, v: float, w: float, t: float
                 ) -> tuple[float, float, float]:
    """Exact unicycle motion over t [s] at constant v [m/s] and w [rad/s]."""
    dphi = w * t
    if abs(dphi) < 1e-9:
        # the chord of a short arc: the mid-heading line
        mid = phi + 0.5 * dphi
        return x + v * t * math.cos(mid), y + v * t * math.sin(mid), phi + dphi
    r = v / w
    return (x + r * (math.sin(phi + dphi) - math.sin(phi)),
            y - r * (math.cos(phi + dphi) - math.cos(phi)), phi + dphi)


__all__ = ['DeliveredMotionFit', 'LoopDelayEstimator', 'LoopDelayPredictor', 'unicycle_arc']
