"""controller_node: fixed-rate path tracking from odometry and the reference preview.

Subscribes ``odom`` (nav_msgs/Odometry), ``pose`` (geometry_msgs/PoseWithCovarianceStamped in
``map``, from a localisation) and ``reference/path`` (nav_msgs/Path); publishes ``cmd_vel``
(geometry_msgs/TwistStamped, or Twist with ``use_stamped_cmd_vel: false``) from a
``create_timer`` callback, and ``/diagnostics``.

The robot's pose is taken in the path's frame: the odometry itself for a path in ``odom``, the
odometry carried through the localisation's ``map -> odom`` correction for a path in ``map``;
a path in any other frame stops the robot with the reason. Stale or non-finite inputs give a
zero command and one warning per kind of problem (not one per step), never an exception. A
robot that is commanded but does not move is reported as ``blocked``, one far from the
reference as ``off the path``, never as ``tracking``.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.qos import QoSProfile

from chaos_patrol.config import param
from chaos_patrol.control.base import SafeController
from chaos_patrol.control.registry import ControllerSuiteConfig, make_controller
from chaos_patrol.frames import prefixed
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, RobotPose, cmd_vel_type,
                                       path_arrays, publish_final, run_node, twist_msg)
from chaos_patrol.patrol import MonitorConfig, TrackingMonitor

#: Controllers whose state is learned online: a change of the limits alone keeps it.
LEARNING_CONTROLLERS = ('t3fpc', 't2fpc')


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
    frame_prefix: str = param('', 'prefix of this robot\'s frames (e.g. robot1/); map is '
                              'shared', read_only=True)
    base_frame_id: str = param('base_link', 'frame_id of the stamped command (prefixed)',
                               read_only=True)
    odom_frame_id: str = param('odom', 'frame of the odometry (prefixed)', read_only=True)
    map_frame_id: str = param('map', 'frame of the localised pose on "pose" (not prefixed)',
                              read_only=True)
    monitor: MonitorConfig = field(default_factory=MonitorConfig)
    control: ControllerSuiteConfig = field(default_factory=ControllerSuiteConfig)


def _problem_kind(problem: str | None) -> str | None:
    """The problem without its changing details (ages, values): what a log line is about."""
    return None if problem is None else problem.split(' (')[0]


class ControllerNode(Node):
    """Thin adapter: messages in, arrays to the controller, a limited command out."""

    def __init__(self, **kwargs):
        super().__init__('controller_node', **kwargs)
        self.params = ConfigParameters(self, ControllerNodeConfig, on_change=self.on_config)
        c = self.params.config
        self.config = c
        self.controller = make_controller(c.control)
        self.safe = SafeController(self.controller, c.control.limits)
        self.monitor = TrackingMonitor(c.monitor)
        self.dt = 1.0 / c.rate_hz
        self.robot = RobotPose(self, prefixed(c.frame_prefix, c.odom_frame_id),
                               c.map_frame_id)
        self.ref_times: np.ndarray | None = None
        self.ref_pts: np.ndarray | None = None
        self.ref_frame = ''
        self.ref_time = -math.inf
        self.stop_reason: str | None = 'waiting for odometry and reference'
        self.stops = 0
        self.rebuilds = 0
        self.step_times: deque = deque(maxlen=500)
        self.create_subscription(Path, 'reference/path', self.on_path, QoSProfile(depth=1))
        self.pub_cmd = self.create_publisher(cmd_vel_type(c.use_stamped_cmd_vel), 'cmd_vel', 10)
        self.diag = Diagnostics(self)
        self.timer = self.create_timer(self.dt, self.on_timer)
        self.diag_timer = self.create_timer(1.0, self.on_diagnostics)
        self.get_logger().info(f'controller {self.controller.name} at {c.rate_hz:g} Hz'
                               + _prediction_note(self.controller))

    # ------------------------------------------------------------------ inputs
    def now_s(self) -> float:
        """Node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9

    def on_path(self, msg: Path) -> None:
        """Keep the latest reference preview."""
        times, pts = path_arrays(msg)
        if len(times) == 0:
            return
        self.ref_times, self.ref_pts = times, pts
        self.ref_frame = msg.header.frame_id
        self.ref_time = self.now_s()

    def on_config(self, config: ControllerNodeConfig) -> None:
        """Apply accepted runtime parameter changes.

        The controller is rebuilt only when its own section or the choice of controller
        changes. A change of the limits alone keeps a learning controller (what t3fpc has
        identified so far) and applies the new limits to every command from the next step;
        the channel bound it derived from ``v_max_mps`` at start-up stays (set
        ``control.fpc.u_bound_mps`` to change it).
        """
        old, self.config = self.config, config
        self.monitor.config = config.monitor
        if old.control == config.control:
            return
        limits_only = dataclasses.replace(old.control, limits=config.control.limits) == \
            config.control
        if limits_only and config.control.controller in LEARNING_CONTROLLERS:
            self.controller.limits = config.control.limits
            self.safe.limits = config.control.limits
            self.get_logger().info('limits changed: controller state kept')
            return
        self.controller = make_controller(config.control)
        self.safe = SafeController(self.controller, config.control.limits)
        self.rebuilds += 1
        self.get_logger().info(f'parameters changed: new controller {self.controller.name}'
                               + _prediction_note(self.controller))

    # ------------------------------------------------------------------ control
    def _inputs_problem(self, now: float, pose) -> str | None:
        c = self.config
        if self.ref_times is None:
            return 'waiting for the reference'
        if now - self.robot.odom_time > c.odom_timeout_s:
            return f'odometry stale ({now - self.robot.odom_time:.2f} s old)'
        if now - self.ref_time > c.reference_timeout_s:
            return f'reference stale ({now - self.ref_time:.2f} s old)'
        if not np.all(np.isfinite(pose)):
            return 'odometry not finite'
        if not np.all(np.isfinite(self.ref_pts)) or not np.all(np.isfinite(self.ref_times)):
            return 'reference not finite'
        if self.ref_times[-1] < now:
            return 'reference preview ends in the past'
        return None

    def on_timer(self) -> None:
        """One control step at the fixed rate."""
        c = self.config
        now = self.now_s()
        pose, problem = (None, 'waiting for the reference') if self.ref_times is None else \
            self.robot.in_frame(self.ref_frame)
        if problem is None:
            problem = self._inputs_problem(now, pose)
        ref = None
        if problem is None:
            n = int(round(c.preview_s / self.dt)) + 1
            times = now + self.dt * np.arange(n)
            ref = np.column_stack([np.interp(times, self.ref_times, self.ref_pts[:, 0]),
                                   np.interp(times, self.ref_times, self.ref_pts[:, 1])])
        # the controller is reset when the kind of problem changes, not when an age ticks
        result = self.safe.step(pose if pose is not None else np.full(3, np.nan), ref,
                                self.dt, _problem_kind(problem))
        if math.isfinite(result.step_time_s):
            self.step_times.append(result.step_time_s)
        if problem is None and result.problem is not None:
            problem = result.problem
        kind = _problem_kind(problem)
        if kind is not None and kind != _problem_kind(self.stop_reason):
            self.get_logger().warning(f'stopping the robot: {problem}')
            self.stops += 1
        elif kind is None and self.stop_reason is not None:
            self.get_logger().info('inputs healthy: following the reference')
            self.monitor.reset()
        self.stop_reason = problem
        if problem is None:
            self.monitor.update(now, pose, ref[0], result.command)
        self.publish_cmd(result.command)

    def publish_cmd(self, cmd) -> None:
        """Publish a velocity command."""
        c = self.config
        self.pub_cmd.publish(twist_msg(c.use_stamped_cmd_vel, self.get_clock().now().to_msg(),
                                       prefixed(c.frame_prefix, c.base_frame_id),
                                       cmd[0], cmd[1]))

    def on_diagnostics(self) -> None:
        """Report the tracking state (tracking, off the path, blocked, stopped)."""
        values = {'controller': self.controller.name, 'stops': self.stops,
                  'rebuilds': self.rebuilds, 'frame_errors': self.robot.frame_errors,
                  'reference_frame': self.ref_frame}
        backend = getattr(getattr(self.controller, 'horizon', None), 'backend', None)
        if backend is not None:
            values['horizon_prediction'] = backend
        if self.step_times:
            st = np.array(self.step_times) * 1e3
            values['step_ms_median'] = float(np.median(st))
            values['step_ms_p99'] = float(np.quantile(st, 0.99))
        if self.stop_reason is not None:
            self.diag.publish(Diagnostics.WARN, f'robot stopped: {self.stop_reason}', values)
            return
        m = self.monitor
        values['error_m'] = m.error_m
        if m.state == 'tracking':
            self.diag.publish(Diagnostics.OK, 'tracking', values)
        elif m.state == 'blocked':
            self.diag.publish(Diagnostics.WARN, f'blocked: commanded but not moving for '
                              f'{m.blocked_s:.0f} s, {m.error_m:.2f} m from the reference',
                              values)
        else:
            self.diag.publish(Diagnostics.WARN, f'off the path: {m.error_m:.2f} m from the '
                              'reference', values)

    def on_exit(self) -> None:
        """Leave the robot with a zero command, acknowledged by the base, and say so."""
        c = self.config
        self.timer.cancel()
        acked = publish_final(self.pub_cmd, twist_msg(
            c.use_stamped_cmd_vel, self.get_clock().now().to_msg(),
            prefixed(c.frame_prefix, c.base_frame_id), 0.0, 0.0))
        self.diag.publish_final('shut down: zero command sent',
                                {'zero_command_acknowledged': acked})


def _prediction_note(controller) -> str:
    """Which implementation of the horizon prediction a fuzzy controller runs (for the log)."""
    reason = getattr(getattr(controller, 'horizon', None), 'backend_reason', None)
    return '' if reason is None else f'; horizon prediction: {reason}'


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol controller_node``."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
