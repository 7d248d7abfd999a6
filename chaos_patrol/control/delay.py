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

Both read the same record, :class:`MotionHistory` (the cumulative distance and turn of the
commands sent, and the measured poses since the last gap with the heading unwrapped); a
controller keeps one and hands it to both, so each command and pose is recorded once.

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


class MotionHistory:
    """The commands sent and the poses measured, recorded once for the estimators reading them.

    Keeps the cumulative sums of ``w h`` and ``v h`` of the commands (``sums``: row 0 the
    turn, row 1 the distance; the newest last), the count of commands pushed, and the
    poses measured since the last gap (x, y and the heading unwrapped onto a continuous
    line), the newest last. How much of each it keeps is what the readers ask for
    (:meth:`require`, before the first record).

    Use, each period: :meth:`observe` with the pose measured now, then the readers' updates
    (:meth:`LoopDelayEstimator.update`, :meth:`DeliveredMotionFit.update`), then
    :meth:`push` with the command sent now.

    Parameters
    ----------
    period_s : float
        The control period h [s] (each command is held for it).
    """

    #: Records between two moves of the sums to the front of their buffer.
    _SPARE = 256

    def __init__(self, period_s: float):
        period_s = float(period_s)
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f'period_s: expected a finite period > 0, got {period_s!r}')
        self.period_s = period_s
        self.n_sums = 1
        self.n_poses = 1
        self.reset()

    def require(self, n_sums: int, n_poses: int) -> None:
        """Keep at least ``n_sums`` cumulative sums and ``n_poses`` poses (before any
        record)."""
        if self.pushed or self.poses:
            raise RuntimeError('MotionHistory.require: already recording')
        self.n_sums = max(self.n_sums, int(n_sums))
        self.n_poses = max(self.n_poses, int(n_poses))
        self.reset()

    def reset(self) -> None:
        """Forget everything (the sums start at 0)."""
        self._buf = np.zeros((2, self.n_sums + self._SPARE))
        self._newest = self.n_sums - 1                 # the slots before it hold the zeros
        self._last = [0.0, 0.0]
        self.pushed = 0
        self.poses: deque = deque(maxlen=self.n_poses)

    def observe(self, pose) -> None:
        """Record the pose measured now (None or non-finite: missing, the poses restart)."""
        if pose is None or len(pose) != 3 or not all(map(math.isfinite, pose)):
            self.poses.clear()
            return
        x, y, phi = (float(p) for p in pose)
        if self.poses:
            last = self.poses[-1][2]
            phi = last + math.remainder(phi - last, 2.0 * math.pi)
        self.poses.append((x, y, phi))

    def push(self, cmd) -> None:
        """Record the command [v, w] sent now (non-finite: 0, 0)."""
        v, w = float(cmd[0]), float(cmd[1])
        if not (math.isfinite(v) and math.isfinite(w)):
            v = w = 0.0
        h = self.period_s
        k = self._newest + 1
        buf = self._buf
        if k == buf.shape[1]:                      # full: the newest n_sums - 1 to the front
            buf[:, :self.n_sums - 1] = buf[:, k - self.n_sums + 1:]
            k = self.n_sums - 1
        turn, dist = self._last
        turn = turn + w * h
        dist = dist + v * h
        buf[0, k] = turn
        buf[1, k] = dist
        self._last = [turn, dist]
        self._newest = k
        self.pushed += 1

    def sums(self, n: int) -> np.ndarray:
        """The newest ``n`` (<= ``n_sums``) cumulative sums, (2, n), oldest first (a view)."""
        k = self._newest
        return self._buf[:, k - n + 1:k + 1]

    def increments(self, window: int, n_ends: int) -> np.ndarray:
        """Turn and distance of the commands over ``window`` periods ending d = 0..n_ends-1
        periods before the newest: (2, n_ends), column d (needs window + n_ends <= n_sums)."""
        k = self._newest
        buf = self._buf
        ahead = buf[:, k - n_ends + 1:k + 1]
        behind = buf[:, k - n_ends + 1 - window:k + 1 - window]
        return (ahead - behind)[:, ::-1]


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
    history : MotionHistory, optional
        The record to read, shared with other readers (its period must be ``period_s``);
        then the owner records into it and calls :meth:`update`. Default: an own record,
        fed by :meth:`push`.
    compiled : bool or None
        Run the least squares as the compiled kernel
        (:func:`chaos_patrol.control.horizon_kernel.delay_costs`, the same numbers): None
        (default) when numba is available, False never.
    """

    def __init__(self, prior_s: float, max_s: float, period_s: float, window: int = 10,
                 memory_s: float = 6.0, contrast: float = 0.5,
                 history: MotionHistory | None = None, compiled: bool | None = None):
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
        self._own = history is None
        self.history = _attach(history, self.period_s, self.window + self.n_candidates + 1,
                               self.window + 1)
        self._kernel = None
        if compiled is not False:
            from chaos_patrol.control.horizon import load_kernels   # (numba, if installed)
            self._kernel = load_kernels()[0]
        self.reset()

    def reset(self) -> None:
        """Forget everything; the estimate is the prior (and the record, if it is our own)."""
        if self._own:
            self.history.reset()
        self._sxx = np.zeros((3, self.n_candidates))    # sums of x0 x0, x0 x1, x1 x1
        self._sxy = np.zeros((2, self.n_candidates))    # sums of x0 y, x1 y
        self._syy = 0.0
        self.estimate_s = self.prior_s
        self.costs = np.zeros(self.n_candidates)

    def push(self, cmd, heading: float | None) -> float:
        """Take the heading measured now (None: missing) and the command sent now [v, w]
        (into the estimator's own record: :meth:`update` between its observe and push).

        Returns the delay estimate [s].
        """
        ok = heading is not None and math.isfinite(heading)
        self.history.observe((0.0, 0.0, heading) if ok else None)
        self.update()
        self.history.push(cmd)
        return self.estimate_s

    def update(self) -> float:
        """Update from the record (the pose of now observed, the command of now not yet
        pushed); returns the delay estimate [s]."""
        record = self.history
        W = self.window
        if len(record.poses) > W and record.pushed >= W + self.n_candidates + 1:
            self._update(record.poses[-1][2] - record.poses[-1 - W][2])
        return self.estimate_s

    def _update(self, measured: float) -> None:
        # the heading now minus window periods ago, against the commands sent over the
        # window periods ending d periods ago (d = 0: the last command, sent one period ago)
        lam = self.forget
        if self._kernel is not None:
            self._syy = lam * self._syy + measured * measured
            costs = np.empty(self.n_candidates)
            record = self.history
            self._kernel.delay_costs(record._buf, record._newest, self.window, measured, lam,
                                     self._sxx, self._sxy, self._syy, costs)
            self.costs = costs
            self._choose()
            return
        turn, dist = self.history.increments(self.window, self.n_candidates)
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
    history : MotionHistory, optional
        The record to read, shared with other readers (as for
        :class:`LoopDelayEstimator`); default an own record, fed by :meth:`push`.
    """

    def __init__(self, period_s: float, max_delay_s: float, window: int = 25,
                 memory_s: float = 4.0, shrink: float = 0.01,
                 history: MotionHistory | None = None):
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
        self._own = history is None
        self.history = _attach(history, self.period_s, self.window + self.n_delays + 1,
                               self.window + 1)
        self.reset()

    def reset(self) -> None:
        """Forget everything; A = I (and the record, if it is our own)."""
        if self._own:
            self.history.reset()
        # forgotten sums of x0 x0, x0 x1, x1 x1, x0 r_v, x1 r_v, x0 r_w, x1 r_w
        self._sums = [0.0] * 7
        self.gain = np.eye(2)

    def push(self, cmd, pose, delay_s: float) -> np.ndarray:
        """Take the pose measured now (None or non-finite: missing), the delay estimate
        [s] and the command sent now [v, w] (into the fit's own record: :meth:`update`
        between its observe and push); returns A (2, 2)."""
        self.history.observe(pose)
        self.update(delay_s)
        self.history.push(cmd)
        return self.gain

    def update(self, delay_s: float) -> np.ndarray:
        """Update from the record (the pose of now observed, the command of now not yet
        pushed) with the delay estimate [s]; returns A (2, 2)."""
        record = self.history
        if len(record.poses) > self.window and \
                record.pushed >= self.window + self.n_delays + 1:
            d = min(max(int(round(delay_s / self.period_s)), 0), self.n_delays - 1)
            self._update(d)
        return self.gain

    def _update(self, d: int) -> None:
        # the commands of the window periods ending d periods ago (d = 0: the last one)
        sums = self.history.sums(d + self.window + 1)
        x0d = float(sums[1, -1 - d] - sums[1, 0])
        x1d = float(sums[0, -1 - d] - sums[0, 0])
        poses = self.history.poses
        x0, y0, phi0 = poses[-1 - self.window]
        x1, y1, phi1 = poses[-1]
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


def _attach(history: MotionHistory | None, period_s: float, n_sums: int,
            n_poses: int) -> MotionHistory:
    """The reader's record: a new one, or ``history`` (checked) asked to keep enough."""
    if history is None:
        history = MotionHistory(period_s)
    elif history.period_s != period_s:
        raise ValueError(f'history: its period {history.period_s} s is not the reader\'s '
                         f'{period_s} s')
    history.require(n_sums, n_poses)
    return history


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


__all__ = ['DeliveredMotionFit', 'LoopDelayEstimator', 'LoopDelayPredictor', 'MotionHistory',
           'unicycle_arc']
