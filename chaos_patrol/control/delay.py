"""Prediction of the measured pose over the loop delay (a Smith predictor for a unicycle).

A command sent at t reaches the wheels after the transport delay and the motor lag; the
fractional model of METHOD.md section 4 has no delay term, so a controller that steers the
measured pose corrects what the delay hides one delay late. With the loop's delay D modelled
as a dead time, the robot's velocity at s is the command of s - D, so

    pose(t + D) = pose(t) + integral over [t - D, t) of the commands already sent,

which the controller knows. :class:`LoopDelayPredictor` keeps those commands and integrates
the unicycle exactly along them (arcs); the controller then steers the predicted pose towards
the reference of t + D.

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

    Use: :meth:`predict` with the measured pose at t, then :meth:`push` with the command sent
    at t and the period it is held.
    """

    def __init__(self, delay_s: float):
        delay_s = float(delay_s)
        if not (math.isfinite(delay_s) and delay_s >= 0.0):
            raise ValueError(f'delay_s: expected a finite delay >= 0 s, got {delay_s!r}')
        self.delay_s = delay_s
        self._sent: deque = deque()           # (held for [s], v [m/s], w [rad/s]), oldest first
        self._held = 0.0

    def reset(self) -> None:
        """Forget the commands sent (the robot is assumed at rest)."""
        self._sent.clear()
        self._held = 0.0

    def push(self, cmd, period_s: float) -> None:
        """Record the command [v, w] sent now and held for ``period_s`` [s]."""
        if not (period_s > 0.0) or self.delay_s == 0.0:
            return
        v, w = float(cmd[0]), float(cmd[1])
        if not (math.isfinite(v) and math.isfinite(w)):
            v = w = 0.0
        self._sent.append((float(period_s), v, w))
        self._held += period_s
        while self._sent and self._held - self._sent[0][0] >= self.delay_s:
            self._held -= self._sent.popleft()[0]

    def predict(self, pose) -> np.ndarray:
        """The pose [x, y, phi] at t + D from the measured pose at t (3,)."""
        x, y, phi = (float(p) for p in pose)
        # only the newest D seconds of commands are still in flight
        skip = self._held - self.delay_s
        for held, v, w in self._sent:
            if skip > 0.0:
                cut = min(skip, held)
                held -= cut
                skip -= cut
                if held <= 0.0:
                    continue
            x, y, phi = unicycle_arc(x, y, phi, v, w, held)
        return np.array([x, y, phi])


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


__all__ = ['LoopDelayPredictor', 'unicycle_arc']
