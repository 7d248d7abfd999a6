"""Classic kinematic trackers: Kanayama-type and pure pursuit, with preview feed-forward.

These are what a ROS user would otherwise reach for; they serve as the baseline of the
evaluation and as the first controller of ``controller_node``. Both use only the measured pose
and the reference preview (:mod:`chaos_patrol.control.base`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chaos_patrol.config import param
from chaos_patrol.control.base import Limits, reference_motion, wrap_angle


@dataclass(frozen=True)
class KanayamaConfig:
    """Gains of the Kanayama-type tracker (Kanayama et al. 1990, heading term rate-free)."""

    k_x: float = param(1.5, 'along-track gain [1/s]', low=0.0, high=100.0)
    k_y: float = param(12.0, 'cross-track gain [1/m^2]', low=0.0, high=1000.0)
    k_theta: float = param(2.5, 'heading gain [1/s]', low=0.0, high=100.0)
    min_ref_speed_mps: float = param(0.01, 'below this reference speed the heading aims at '
                                     'the reference point [m/s]', low=0.0, high=1.0)


class KanayamaController:
    """Kanayama-type tracking law with feed-forward from the preview.

    In the robot frame, with errors (e_x, e_y, e_theta) to the reference pose::

        v = v_r cos(e_theta) + k_x e_x
        w = w_r + v_r k_y e_y + k_theta sin(e_theta)

    The reference heading, speed and turn rate come from finite differences of the preview.
    The heading term is not scaled by v_r (as in the original law) so that the robot still
    turns towards a slow chaotic reference.
    """

    name = 'kanayama'

    def __init__(self, config: KanayamaConfig, limits: Limits):
        self.config = config
        self.limits = limits
        self._heading = 0.0

    def reset(self) -> None:
        """Forget the last reference heading."""
        self._heading = 0.0

    def step(self, pose: np.ndarray, ref: np.ndarray, dt: float) -> np.ndarray:
        """Return [v, w] for ``pose`` (3,) and the reference preview ``ref`` (H+1, 2)."""
        c = self.config
        x, y, phi = pose
        dx, dy = ref[0, 0] - x, ref[0, 1] - y
        hint = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-3 else self._heading
        heading, v_r, w_r = reference_motion(ref, dt, hint, c.min_ref_speed_mps)
        self._heading = heading
        cos_p, sin_p = math.cos(phi), math.sin(phi)
        e_x = cos_p * dx + sin_p * dy
        e_y = -sin_p * dx + cos_p * dy
        e_th = float(wrap_angle(heading - phi))
        v = v_r * math.cos(e_th) + c.k_x * e_x
        w = w_r + v_r * c.k_y * e_y + c.k_theta * math.sin(e_th)
        return np.array([v, w])


@dataclass(frozen=True)
class PurePursuitConfig:
    """Pure pursuit on the reference preview, with speed feed-forward."""

    lookahead_s: float = param(0.5, 'lookahead along the preview [s]', low=0.0, high=10.0)
    min_lookahead_m: float = param(0.1, 'shortest lookahead distance [m]', low=0.01, high=5.0)
    k_speed: float = param(1.0, 'gain on the along-track distance to the lookahead point '
                           '[1/s]', low=0.0, high=100.0)
    k_turn: float = param(2.5, 'turn-in-place gain when the target is behind [1/s]',
                          low=0.0, high=100.0)


class PurePursuitController:
    """Pure pursuit of a lookahead point taken from the preview.

    The lookahead point is the preview point ``lookahead_s`` ahead, moved further along the
    preview until it lies at least ``min_lookahead_m`` away. Curvature ``2 y_l / L^2``; speed
    is the reference speed plus ``k_speed`` times the along-track distance beyond the nominal
    lookahead. A target behind the robot is first turned towards in place.
    """

    name = 'pure_pursuit'

    def __init__(self, config: PurePursuitConfig, limits: Limits):
        self.config = config
        self.limits = limits

    def reset(self) -> None:
        """Pure pursuit keeps no state."""

    def step(self, pose: np.ndarray, ref: np.ndarray, dt: float) -> np.ndarray:
        """Return [v, w] for ``pose`` (3,) and the reference preview ``ref`` (H+1, 2)."""
        c = self.config
        x, y, phi = pose
        k = min(len(ref) - 1, int(round(c.lookahead_s / dt)))
        d = np.hypot(ref[:, 0] - x, ref[:, 1] - y)
        far = np.nonzero(d[k:] >= c.min_lookahead_m)[0]
        k = k + int(far[0]) if len(far) else len(ref) - 1
        dx, dy = ref[k, 0] - x, ref[k, 1] - y
        cos_p, sin_p = math.cos(phi), math.sin(phi)
        x_l = cos_p * dx + sin_p * dy
        y_l = -sin_p * dx + cos_p * dy
        dist2 = x_l * x_l + y_l * y_l
        _, v_r, _ = reference_motion(ref, dt)
        if dist2 < 1e-12:
            return np.array([0.0, 0.0])
        if x_l <= 0.0:
            return np.array([0.0, c.k_turn * math.atan2(y_l, x_l)])
        nominal = max(v_r * k * dt, c.min_lookahead_m)
        v = max(0.0, v_r + c.k_speed * (math.sqrt(dist2) - nominal))
        return np.array([v, v * 2.0 * y_l / dist2])
