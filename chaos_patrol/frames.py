"""Planar frames (REP 105): ``map`` -> ``odom`` -> ``base_link`` without tf2.

The patrol area lives in ``map``. Odometry (``odom``) is continuous but drifts; a localisation
(AMCL, a SLAM system, or the simulated base) publishes the robot's pose in ``map`` now and then.
:class:`MapOdomTracker` keeps the correction ``map -> odom`` from the latest localised pose and
the odometry at its stamp, and gives the pose in ``map`` at the odometry's rate, as tf2 would
(the PyPI ROS wheels have no tf2_ros). :class:`DeadReckoning` is the simulated base's wheel
odometry: the true motion integrated with speed noise and a scale error, so it drifts
continuously instead of jumping.

Poses are ``(x, y, yaw)`` arrays. Pure numpy; no ROS.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


def compose(a, b) -> np.ndarray:
    """``a ∘ b``: pose ``b`` given in frame ``a``, expressed in ``a``'s parent frame."""
    ax, ay, at = a
    bx, by, bt = b
    c, s = math.cos(at), math.sin(at)
    return np.array([ax + c * bx - s * by, ay + s * bx + c * by,
                     math.atan2(math.sin(at + bt), math.cos(at + bt))])


def inverse(a) -> np.ndarray:
    """The inverse transform of pose ``a``."""
    ax, ay, at = a
    c, s = math.cos(at), math.sin(at)
    return np.array([-c * ax - s * ay, s * ax - c * ay, -at])


def prefixed(prefix: str, frame: str) -> str:
    """``frame`` with the robot's frame prefix (``robot1/`` + ``odom``); '' leaves it alone."""
    if not prefix:
        return frame
    return prefix.rstrip('/') + '/' + frame


class MapOdomTracker:
    """The robot's pose in ``map`` from odometry and an occasional localised pose.

    Parameters
    ----------
    history_s
        How much odometry to keep for matching a localised pose to its stamp [s].
    """

    def __init__(self, history_s: float = 2.0):
        self.history_s = history_s
        self._odom: deque[tuple[float, np.ndarray]] = deque()
        self.map_to_odom: np.ndarray | None = None
        self.localized_at = -math.inf

    @property
    def localized(self) -> bool:
        """True once a localised pose has given the correction."""
        return self.map_to_odom is not None

    def add_odometry(self, t: float, pose) -> None:
        """Record an odometry pose (in ``odom``) at stamp ``t`` [s]."""
        self._odom.append((float(t), np.asarray(pose, dtype=float)))
        while self._odom and self._odom[0][0] < t - self.history_s:
            self._odom.popleft()

    def odometry_at(self, t: float) -> np.ndarray | None:
        """Odometry pose at stamp ``t`` (interpolated; the nearest end outside the history)."""
        if not self._odom:
            return None
        times = [s for s, _ in self._odom]
        i = int(np.searchsorted(times, t))
        if i <= 0:
            return self._odom[0][1]
        if i >= len(times):
            return self._odom[-1][1]
        (t0, p0), (t1, p1) = self._odom[i - 1], self._odom[i]
        f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        yaw = p0[2] + f * math.atan2(math.sin(p1[2] - p0[2]), math.cos(p1[2] - p0[2]))
        return np.array([p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1]), yaw])

    def add_localized(self, t: float, pose_in_map) -> bool:
        """Use a localised pose (in ``map``) at stamp ``t``; False if no odometry yet."""
        odom = self.odometry_at(t)
        if odom is None:
            return False
        self.map_to_odom = compose(np.asarray(pose_in_map, dtype=float), inverse(odom))
        self.localized_at = t
        return True

    def pose_in_map(self) -> np.ndarray | None:
        """Latest odometry pose carried into ``map`` (None before localisation)."""
        if self.map_to_odom is None or not self._odom:
            return None
        return compose(self.map_to_odom, self._odom[-1][1])


class DeadReckoning:
    """Wheel odometry of the simulated base: integrated measured twist, continuous, drifting.

    Each step integrates ``v * (1 + scale_error) + noise`` and ``w + noise`` (unicycle), so
    the odometry pose is continuous (REP 105) and its error grows with the distance driven.
    The ``odom`` frame starts at the robot's start pose (odometry ``(0, 0, 0)``).
    """

    def __init__(self, rng: np.random.Generator, speed_noise: float = 0.02,
                 yaw_rate_noise: float = 0.01, scale_error: float = 0.01):
        self.rng = rng
        self.speed_noise = speed_noise
        self.yaw_rate_noise = yaw_rate_noise
        self.scale_error = scale_error
        self.pose = np.zeros(3)

    def step(self, v: float, w: float, dt: float) -> np.ndarray:
        """Advance by ``dt`` with the true body twist (v, w); return the odometry pose."""
        if dt <= 0.0:
            return self.pose
        moving = abs(v) > 1e-6 or abs(w) > 1e-6    # a standing robot's odometry stands still
        vm = v * (1.0 + self.scale_error)
        wm = w
        if moving:
            vm += self.speed_noise * abs(v) * self.rng.normal()
            wm += self.yaw_rate_noise * self.rng.normal()
        x, y, th = self.pose
        mid = th + 0.5 * wm * dt
        self.pose = np.array([x + vm * dt * math.cos(mid), y + vm * dt * math.sin(mid),
                              math.atan2(math.sin(th + wm * dt), math.cos(th + wm * dt))])
        return self.pose
