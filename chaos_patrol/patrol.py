"""Patrol bookkeeping shared by the nodes: the operator's patrol state and the tracking monitor.

* :class:`PatrolState` -- what the operator asked for (``idle`` until started, ``patrolling``,
  ``paused``, ``stopped``) and what is allowed next; the reference and controller nodes map it
  onto their lifecycle and publish it on ``/diagnostics``.
* :class:`TrackingMonitor` -- tells "tracking" from "off the path" and "blocked" (commanded
  but not moving: the IR guard stopped the robot, a wheel is stuck, the robot is held), so a
  robot that does not follow its reference is never reported as tracking.

Pure Python and numpy; no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import param

#: The operator's commands and the states they lead to.
TRANSITIONS = {
    'idle': {'start': 'patrolling', 'stop': 'stopped'},
    'patrolling': {'pause': 'paused', 'stop': 'stopped'},
    'paused': {'start': 'patrolling', 'resume': 'patrolling', 'stop': 'stopped'},
    'stopped': {'start': 'patrolling'},
}


class PatrolState:
    """The operator's patrol state machine.

    ``start`` from ``idle`` or ``stopped`` begins a new path from the robot's pose; from
    ``paused`` (as ``resume``) it continues the paused path.
    """

    def __init__(self, state: str = 'idle'):
        if state not in TRANSITIONS:
            raise ValueError(f'patrol state {state!r}: expected one of {sorted(TRANSITIONS)}')
        self.state = state

    def allowed(self) -> list[str]:
        """Commands accepted in the current state."""
        return sorted(TRANSITIONS[self.state])

    def command(self, name: str) -> tuple[bool, str]:
        """Apply an operator command; return (accepted, message)."""
        target = TRANSITIONS[self.state].get(name)
        if target is None:
            return False, f'{name!r} not possible while {self.state} (allowed: {self.allowed()})'
        before, self.state = self.state, target
        return True, f'{before} -> {target}'


@dataclass(frozen=True)
class MonitorConfig:
    """When the controller reports a robot as off the path or blocked."""

    off_path_error_m: float = param(0.5, 'a tracking error above this is reported as "off '
                                    'the path", not "tracking" [m]', low=0.01, high=100.0)
    blocked_after_s: float = param(2.0, 'commanded but not moving for this long is reported '
                                   'as "blocked" [s]', low=0.1, high=60.0)
    moving_speed_mps: float = param(0.01, 'measured speed below this counts as not moving '
                                    '[m/s]', low=0.0, high=1.0)
    commanded_speed_mps: float = param(0.03, 'commanded speed above this counts as asked to '
                                       'move [m/s]', low=0.0, high=1.0)


class TrackingMonitor:
    """Classify each control step as ``tracking``, ``off the path`` or ``blocked``.

    ``blocked``: for ``blocked_after_s`` the command asked for motion and the measured position
    did not move. ``off the path``: the position error exceeds ``off_path_error_m``.
    """

    def __init__(self, config: MonitorConfig):
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the history (after a stop or a pause)."""
        self._since: float | None = None
        self._anchor: np.ndarray | None = None
        self._anchor_t = 0.0
        self.error_m = math.nan
        self.state = 'tracking'
        self.blocked_s = 0.0

    def update(self, t: float, pose, ref_point, cmd) -> str:
        """Record one step (time [s], pose (x, y, ...), reference point (x, y), command (v, w))
        and return the state."""
        c = self.config
        pos = np.asarray(pose[:2], dtype=float)
        self.error_m = float(np.hypot(*(pos - np.asarray(ref_point[:2], dtype=float))))
        if self._anchor is None:
            self._anchor, self._anchor_t = pos, t
        moved = float(np.hypot(*(pos - self._anchor)))
        elapsed = t - self._anchor_t
        # moving: it covered moving_speed_mps * elapsed since the anchor (checked each 0.5 s)
        if elapsed >= 0.5:
            if moved >= c.moving_speed_mps * elapsed:
                self._since = None
            self._anchor, self._anchor_t = pos, t
        asked = abs(float(cmd[0])) > c.commanded_speed_mps
        if not asked:
            self._since = None
        elif self._since is None:
            self._since = t
        self.blocked_s = 0.0 if self._since is None else t - self._since
        if self.blocked_s >= c.blocked_after_s:
            self.state = 'blocked'
        elif self.error_m > c.off_path_error_m:
            self.state = 'off the path'
        else:
            self.state = 'tracking'
        return self.state
