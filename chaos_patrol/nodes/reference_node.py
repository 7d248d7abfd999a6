"""reference_node: publishes the secure chaotic reference path with a short preview.

Publishes (all names relative, so the graph runs under a namespace):

* ``reference/path`` (nav_msgs/Path): the preview, poses stamped with their future times;
* ``reference/point`` (geometry_msgs/PointStamped): the reference point now;
* ``reference/mode`` (std_msgs/Int32): the active switching mode;
* ``reference/switching_signal`` (std_msgs/Float64): only with the public demo key and
  ``publish_switching_signal``, for plots;
* ``/diagnostics``.

The secret key is read from the file named by ``key_file``; neither the key nor anything derived
from it (initial conditions, table, chaotic states) is logged, published or declared.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Int32

from chaos_patrol import keys
from chaos_patrol.config import ConfigError, param
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, StartupError, path_msg,
                                       pose_from_odometry, run_node)
from chaos_patrol.reference import ReferenceBuffer, ReferenceConfig, SecureReference

#: Longest preview the node publishes: a controller needs a horizon, not the future path.
MAX_PREVIEW_S = 2.0


@dataclass(frozen=True)
class ReferenceNodeConfig:
    """Parameters of reference_node (the generator's own are in the ``reference`` section)."""

    key_file: str = param('', 'path of the 256-bit secret key file; empty = public demo key',
                          read_only=True)
    allow_insecure_key_permissions: bool = param(False, 'accept a key file readable by group '
                                                 'or others', read_only=True)
    publish_rate_hz: float = param(20.0, 'rate of the preview and point messages [Hz]',
                                   low=0.5, high=200.0, read_only=True)
    preview_horizon_s: float = param(1.0, 'how far ahead the published preview reaches [s]',
                                     low=0.0, high=MAX_PREVIEW_S)
    preview_step_s: float = param(0.02, 'spacing of the preview poses [s]',
                                  low=0.005, high=1.0)
    frame_id: str = param('odom', 'frame of the published path')
    publish_switching_signal: bool = param(False, 'publish reference/switching_signal for '
                                           'plots; honoured only with the public demo key',
                                           read_only=True)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)


class ReferenceNode(Node):
    """Thin adapter around :class:`chaos_patrol.reference.SecureReference`."""

    def __init__(self, **kwargs):
        super().__init__('reference_node', **kwargs)
        self.params = ConfigParameters(self, ReferenceNodeConfig)
        c = self.params.config
        key = self._load_key(c)
        t0 = time.monotonic()
        try:
            self.buffer = ReferenceBuffer(SecureReference(c.reference, key))
        except ConfigError as exc:
            raise StartupError(f'reference: {exc}') from None
        del key
        self.get_logger().info(f'reference generator ready in {time.monotonic() - t0:.2f} s '
                               f'({len(c.reference.systems)} systems, '
                               f'{c.reference.n_modes} modes, {c.reference.guidance} '
                               'guidance)')
        self.pub_path = self.create_publisher(Path, 'reference/path', 10)
        self.pub_point = self.create_publisher(PointStamped, 'reference/point', 10)
        self.pub_mode = self.create_publisher(Int32, 'reference/mode', 10)
        self.pub_switch = None
        if c.publish_switching_signal and self.demo_key:
            self.pub_switch = self.create_publisher(Float64, 'reference/switching_signal', 10)
        elif c.publish_switching_signal:
            self.get_logger().warning('publish_switching_signal ignored: with a secret key the '
                                      'chaotic state is never published')
        self.diag = Diagnostics(self)
        # the robot's pose tells mapped guidance when the robot is blocked
        self.create_subscription(Odometry, 'odom', self.on_odom, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.start = self.get_clock().now().nanoseconds * 1e-9
        self.published = 0
        self.last_mode = -1
        self.timer = self.create_timer(1.0 / c.publish_rate_hz, self.on_timer)
        self.diag_timer = self.create_timer(1.0, self.on_diagnostics)

    def _load_key(self, c: ReferenceNodeConfig) -> bytes:
        if not c.key_file:
            self.get_logger().warning(keys.DEMO_KEY_WARNING)
            self.demo_key = True
            return keys.DEMO_KEY
        self.demo_key = False
        try:
            return keys.load_key(c.key_file, c.allow_insecure_key_permissions)
        except keys.KeyFileError as exc:
            raise StartupError(str(exc)) from None

    def on_timer(self) -> None:
        """Publish the preview, the current point and the mode."""
        c = self.params.config
        now = self.get_clock().now()
        t_abs = now.nanoseconds * 1e-9
        t = t_abs - self.start
        times, pts = self.buffer.window(t, c.preview_horizon_s, c.preview_step_s)
        stamp = now.to_msg()
        self.pub_path.publish(path_msg(stamp, c.frame_id, times + self.start, pts))
        point = PointStamped()
        point.header.stamp = stamp
        point.header.frame_id = c.frame_id
        point.point.x, point.point.y = float(pts[0, 0]), float(pts[0, 1])
        self.pub_point.publish(point)
        mode, value = self.buffer.mode_at(t)
        if self.pub_switch is not None:
            self.pub_switch.publish(Float64(data=value))
        if mode != self.last_mode:
            self.get_logger().info(f'mode {mode} at t = {t:.1f} s')
            self.last_mode = mode
        self.pub_mode.publish(Int32(data=mode))
        self.published += 1

    def on_odom(self, msg: Odometry) -> None:
        """Hand the robot's pose and its distance from the path to the guidance."""
        pose, _ = pose_from_odometry(msg)
        t = self.get_clock().now().nanoseconds * 1e-9 - self.start
        _, pts = self.buffer.window(t, 0.0, 1.0)
        lag = float(np.hypot(pts[0, 0] - pose[0], pts[0, 1] - pose[1]))
        self.buffer.generator.observe(t, pose, lag)

    def on_diagnostics(self) -> None:
        """Report the generator state (never anything secret)."""
        status = self.buffer.generator.guidance.status()
        state = status.get('guidance_state', 'patrolling')
        level = Diagnostics.WARN if self.demo_key or state != 'patrolling' else Diagnostics.OK
        message = 'public demo key in use' if self.demo_key else 'publishing'
        if state != 'patrolling':
            message = f'{state}: ' + ('holding the path for the robot' if state == 'blocked'
                                      else 'new route from the robot around the blocked cells')
        self.diag.publish(level, message, {'mode': self.last_mode,
                                           'messages_published': self.published, **status})

    def on_shutdown(self) -> None:
        """Nothing to stop: the controller zeroes cmd_vel when the reference goes stale."""


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol reference_node``."""
    return run_node(ReferenceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
