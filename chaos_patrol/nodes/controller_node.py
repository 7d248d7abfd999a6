"""controller_node: fixed-rate path tracking from odometry and the reference preview.

Subscribes ``odom`` (nav_msgs/Odometry) and ``reference/path`` (nav_msgs/Path); publishes
``cmd_vel`` (geometry_msgs/TwistStamped, or Twist with ``use_stamped_cmd_vel: false``) from a
``create_timer`` callback, and ``/diagnostics``. Stale or non-finite odometry or reference gives
a zero command and a diagnostics warning, never an exception.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import QoSProfile

from chaos_patrol.config import param
from chaos_patrol.control.base import SafeController
from chaos_patrol.control.registry import ControllerSuiteConfig, make_controller
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, cmd_vel_type,
                                       path_arrays, pose_from_odometry, publish_final, run_node,
                                       twist_msg)


@dataclass(frozen=True)
class ControllerNodeConfig:
    """Parameters of controller_node."""

    rate_hz: float = param(50.0, 'control rate [Hz]', low=1.0, high=500.0, read_only=True)
    preview_s: float = param(0.6, 'length of the reference preview handed to the controller '
                             '[s]', low=0.0, high=2.0)
    odom_timeout_s: float = param(0.25, 'odometry older than this stops the robot [s]',
                                  low=0.01, high=10.0)
    reference_timeout_s: float = param(0.5, 'a reference preview older than this stops the '
                                       'robot [s]', low=0.01, high=10.0)
    use_stamped_cmd_vel: bool = param(True, 'publish TwistStamped (true) or Twist (false)',
                                      read_only=True)
    base_frame_id: str = param('base_link', 'frame_id of the stamped command',
                               read_only=True)
    control: ControllerSuiteConfig = field(default_factory=ControllerSuiteConfig)


class ControllerNode(Node):
    """Thin adapter: messages in, arrays to the controller, a limited command out."""

    def __init__(self, **kwargs):
        super().__init__('controller_node', **kwargs)
        self.params = ConfigParameters(self, ControllerNodeConfig, on_change=self.on_config)
        c = self.params.config
        self.controller = make_controller(c.control)
        self.safe = SafeController(self.controller, c.control.limits)
        self.dt = 1.0 / c.rate_hz
        self.pose: np.ndarray | None = None
        self.pose_time = -math.inf
        self.ref_times: np.ndarray | None = None
        self.ref_pts: np.ndarray | None = None
        self.ref_time = -math.inf
        self.stop_reason = 'waiting for odometry and reference'
        self.stops = 0
        self.step_times: deque = deque(maxlen=500)
        qos = QoSProfile(depth=1)
        self.create_subscription(Odometry, 'odom', self.on_odom, qos)
        self.create_subscription(Path, 'reference/path', self.on_path, qos)
        self.pub_cmd = self.create_publisher(cmd_vel_type(c.use_stamped_cmd_vel), 'cmd_vel', 10)
        self.diag = Diagnostics(self)
        self.timer = self.create_timer(self.dt, self.on_timer)
        self.diag_timer = self.create_timer(1.0, self.on_diagnostics)
        self.get_logger().info(f'controller {self.controller.name} at {c.rate_hz:g} Hz')

    # ------------------------------------------------------------------ inputs
    def now_s(self) -> float:
        """Node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9

    def on_odom(self, msg: Odometry) -> None:
        """Keep the latest pose and when it arrived."""
        self.pose, _ = pose_from_odometry(msg)
        self.pose_time = self.now_s()

    def on_path(self, msg: Path) -> None:
        """Keep the latest reference preview."""
        times, pts = path_arrays(msg)
        if len(times) == 0:
            return
        self.ref_times, self.ref_pts = times, pts
        self.ref_time = self.now_s()

    def on_config(self, config: ControllerNodeConfig) -> None:
        """Apply accepted runtime parameter changes (a new controller starts from scratch)."""
        self.controller = make_controller(config.control)
        self.safe = SafeController(self.controller, config.control.limits)
        self.get_logger().info(f'parameters changed: controller {self.controller.name}')

    # ------------------------------------------------------------------ control
    def _inputs_problem(self, now: float) -> str | None:
        c = self.params.config
        if self.pose is None or self.ref_times is None:
            return 'waiting for odometry and reference'
        if now - self.pose_time > c.odom_timeout_s:
            return f'odometry stale ({now - self.pose_time:.2f} s old)'
        if now - self.ref_time > c.reference_timeout_s:
            return f'reference stale ({now - self.ref_time:.2f} s old)'
        if not np.all(np.isfinite(self.pose)):
            return 'odometry not finite'
        if not np.all(np.isfinite(self.ref_pts)) or not np.all(np.isfinite(self.ref_times)):
            return 'reference not finite'
        if self.ref_times[-1] < now:
            return 'reference preview ends in the past'
        return None

    def on_timer(self) -> None:
        """One control step at the fixed rate."""
        c = self.params.config
        now = self.now_s()
        problem = self._inputs_problem(now)
        ref = None
        if problem is None:
            n = int(round(c.preview_s / self.dt)) + 1
            times = now + self.dt * np.arange(n)
            ref = np.column_stack([np.interp(times, self.ref_times, self.ref_pts[:, 0]),
                                   np.interp(times, self.ref_times, self.ref_pts[:, 1])])
        result = self.safe.step(self.pose, ref, self.dt, problem)
        if math.isfinite(result.step_time_s):
            self.step_times.append(result.step_time_s)
        problem = result.problem
        if problem is not None and problem != self.stop_reason:
            self.get_logger().warning(f'stopping the robot: {problem}')
            self.stops += 1
        elif problem is None and self.stop_reason is not None:
            self.get_logger().info('inputs healthy: tracking')
        self.stop_reason = problem
        self.publish_cmd(result.command)

    def publish_cmd(self, cmd) -> None:
        """Publish a velocity command."""
        c = self.params.config
        self.pub_cmd.publish(twist_msg(c.use_stamped_cmd_vel, self.get_clock().now().to_msg(),
                                       c.base_frame_id, cmd[0], cmd[1]))

    def on_diagnostics(self) -> None:
        """Report tracking state and controller step time."""
        values = {'controller': self.controller.name, 'stops': self.stops}
        if self.step_times:
            st = np.array(self.step_times) * 1e3
            values['step_ms_median'] = float(np.median(st))
            values['step_ms_p99'] = float(np.quantile(st, 0.99))
        if self.stop_reason is None:
            self.diag.publish(Diagnostics.OK, 'tracking', values)
        else:
            self.diag.publish(Diagnostics.WARN, f'robot stopped: {self.stop_reason}', values)

    def on_shutdown(self) -> None:
        """Leave the robot with a zero command, acknowledged by the base, and say so."""
        c = self.params.config
        self.timer.cancel()
        acked = publish_final(self.pub_cmd, twist_msg(
            c.use_stamped_cmd_vel, self.get_clock().now().to_msg(), c.base_frame_id, 0.0, 0.0))
        self.diag.publish_final('shut down: zero command sent',
                                {'zero_command_acknowledged': acked})


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol controller_node``."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
