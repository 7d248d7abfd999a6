"""serial_bridge_node: the real robot behind a serial port, a drop-in for sim_base_node.

Same topics and types as :mod:`chaos_patrol.nodes.sim_base_node`: subscribes ``cmd_vel``
(TwistStamped, or Twist if ``use_stamped_cmd_vel`` is false); publishes ``odom``
(nav_msgs/Odometry, odom -> base_link), ``imu`` (sensor_msgs/Imu, yaw rate only),
``ir/<sensor>`` (sensor_msgs/Range, INFRARED), ``/diagnostics`` with the link health, and
odom -> base_link on ``/tf`` when tf2_ros is installed. (``ground_truth`` exists only in
simulation.)

A managed (lifecycle) node: *configure* opens the port (and keeps reconnecting), *activate*
lets velocity commands enable the motors (the first fresh ``cmd_vel`` after activation does),
*deactivate* commands zero with the motors disabled, *cleanup* closes the port. With
``autostart`` (default) it configures and activates itself.

The node is a thin adapter: the serial port lives in the I/O thread of
:class:`chaos_patrol.link.host.SerialLink` and the session logic in
:class:`chaos_patrol.link.host.BridgeCore`; the timers here only move data between them and
ROS messages, so no callback ever waits for the port. The protocol is docs/protocol.md
(version 2: encrypted and authenticated under the robot's link key, ``link_key_file``).
"""

from __future__ import annotations

import functools
import time

from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import QoSProfile
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.time import Duration
from sensor_msgs.msg import Imu, Range

from chaos_patrol import keys
from chaos_patrol.link.host import BridgeConfig, BridgeCore, SerialLink, TelemetrySample
from chaos_patrol.frames import prefixed
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, OdomTf, StartupError,
                                       autostart, cmd_vel_type, graph_exposure, imu_msg,
                                       lifecycle_state, odometry_msg, range_msgs, run_node,
                                       twist_from_msg)
from chaos_patrol.ranging import SENSOR_NAMES, SENSOR_YAWS

_LEVELS = {'ok': Diagnostics.OK, 'warn': Diagnostics.WARN, 'error': Diagnostics.ERROR}


def _contained(method):
    """Run a callback so that an unexpected error is logged and counted, never fatal.

    The bridge is what stands between the controller and the motors: a bug in one frame's
    handling must not take the node (and the watchdog's feeder) down with it.
    """
    @functools.wraps(method)
    def wrapper(self, *args):
        if self.core is None:                 # not configured: no port, nothing to do
            return None
        try:
            return method(self, *args)
        except Exception as exc:      # logged with its type, counted, on /diagnostics
            self.internal_errors += 1
            self.get_logger().error(f'{method.__name__}: {type(exc).__name__}: {exc}',
                                    throttle_duration_sec=1.0)
    return wrapper


class SerialBridgeNode(LifecycleNode):
    """ROS adapter around :class:`chaos_patrol.link.host.BridgeCore`."""

    def __init__(self, **kwargs):
        super().__init__('serial_bridge_node', **kwargs)
        self.params = ConfigParameters(self, BridgeConfig, on_change=self.on_config)
        c = self.params.config
        # a bad file, or none where demo keys are refused: a start-up error
        self.link_key = load_link_key(c.link_key_file, c.allow_demo_keys)
        if self.link_key is None:
            self.get_logger().warning(keys.DEMO_LINK_KEY_WARNING)
        exposed = graph_exposure('the motors\' velocity commands (cmd_vel: anyone there can '
                                 'drive the robot past the encrypted radio link)')
        if exposed:
            self.get_logger().warning(exposed)
        self.link: SerialLink | None = None
        self.core: BridgeCore | None = None
        self.active = False
        self.frame_prefix = self.declare_parameter('frame_prefix', '', ParameterDescriptor(
            name='frame_prefix', read_only=True,
            description="prefix of this robot's frames (e.g. robot1/)")).value
        self.odom_frame = prefixed(self.frame_prefix, c.odom_frame_id)
        self.base_frame = prefixed(self.frame_prefix, c.base_frame_id)
        self.create_subscription(cmd_vel_type(c.use_stamped_cmd_vel), 'cmd_vel', self.on_cmd,
                                 QoSProfile(depth=1))
        self.pub_odom = self.create_publisher(Odometry, 'odom', 10)
        self.pub_imu = self.create_publisher(Imu, 'imu', 10)
        self.pub_ir = [self.create_publisher(Range, f'ir/{name}', 10) for name in SENSOR_NAMES]
        self.diag = Diagnostics(self, hardware_id=f'chaos_patrol serial {c.port}')
        self.tf = OdomTf(self, c.publish_tf)
        self._link_state = None
        self.internal_errors = 0
        self.create_timer(1.0 / c.command_rate_hz, self.on_command_timer)
        self.create_timer(0.01, self.on_poll)
        self.create_timer(1.0 / c.heartbeat_rate_hz, self.on_heartbeat_timer)
        self.create_timer(1.0, self.on_diagnostics)
        autostart(self)

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state) -> TransitionCallbackReturn:
        """Open the port (the I/O thread keeps reconnecting) and start the session logic."""
        c = self.params.config
        self.link = SerialLink(c.port, c.baud, c.reconnect_period_s)
        self.core = BridgeCore(c, self.link, self.link_key or keys.DEMO_LINK_KEY, SENSOR_YAWS,
                               demo_key=self.link_key is None)
        self.core.disable_motors()
        self.link.start()
        self.get_logger().info(f'serial bridge on {c.port} at {c.baud} baud')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        """Let fresh velocity commands enable the motors."""
        self.active = True
        self.get_logger().info('active: the next fresh cmd_vel enables the motors')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        """Zero and disable the motors; keep the link up."""
        self.active = False
        self.core.disable_motors()
        self.core.command_tick()
        self.get_logger().info('inactive: motors disabled')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        """Disable the motors and close the port."""
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def _close(self) -> None:
        if self.link is None:
            return
        self.link.stop(final=self.core.goodbye_frame())
        self.link, self.core = None, None

    def on_config(self, config: BridgeConfig) -> None:
        """Apply accepted runtime parameter changes."""
        if self.core is not None:
            self.core.apply_config(config)

    @_contained
    def on_command_timer(self) -> None:
        """Send the guarded wheel command to the MCU."""
        self.core.command_tick()

    @_contained
    def on_heartbeat_timer(self) -> None:
        """Send a heartbeat (round-trip time)."""
        self.core.heartbeat()

    @_contained
    def on_cmd(self, msg) -> None:
        """Latest velocity command (checked by the core)."""
        if not self.active:                   # inactive: the motors stay disabled
            return
        v, w = twist_from_msg(msg)
        if not self.core.on_cmd_vel(v, w):
            self.get_logger().warning(f'rejected cmd_vel ({v!r}, {w!r}): commanding zero',
                                      throttle_duration_sec=1.0)

    @_contained
    def on_poll(self) -> None:
        """Handle received frames, publish telemetry, report link changes at once."""
        for sample in self.core.poll():
            self.publish(sample)
        state = (self.core.link_up, self.link.connected)
        if state != self._link_state:
            if self._link_state is not None:
                if state[0]:
                    self.get_logger().info('link up')
                else:
                    self.get_logger().warning('link down' if state[1] else
                                              'link down: port not open')
            self._link_state = state
            self.on_diagnostics()

    def _stamp(self, t_mono: float):
        age = max(0.0, time.monotonic() - t_mono)
        return (self.get_clock().now() - Duration(nanoseconds=int(age * 1e9))).to_msg()

    def publish(self, s: TelemetrySample) -> None:
        """Publish odometry, IMU and the eight ranges of one telemetry frame."""
        c = self.params.config
        stamp = self._stamp(s.t)
        self.pub_odom.publish(odometry_msg(stamp, s.pose, s.twist, self.odom_frame,
                                           self.base_frame, c.odom_position_var_m2,
                                           c.odom_heading_var_rad2, c.odom_speed_var,
                                           c.gyro_var_rps2))
        self.tf.send(stamp, s.pose, self.odom_frame, self.base_frame)
        self.pub_imu.publish(imu_msg(stamp, self.base_frame, s.yaw_rate, c.gyro_var_rps2))
        for pub, msg in zip(self.pub_ir, range_msgs(stamp, SENSOR_NAMES, s.ranges,
                                                    c.ir_field_of_view_rad, c.ir_min_range_m,
                                                    c.ir_max_range_m, self.frame_prefix)):
            pub.publish(msg)

    def on_diagnostics(self) -> None:
        """Publish the link health and the guard state on /diagnostics."""
        if self.core is None:
            self.diag.publish(Diagnostics.WARN, f'{lifecycle_state(self)}: port closed',
                              {'lifecycle_state': lifecycle_state(self)})
            return
        self._report()

    @_contained
    def _report(self) -> None:
        level, message, values = self.core.health()
        values['internal_errors'] = self.internal_errors
        values['lifecycle_state'] = lifecycle_state(self)
        if not self.active:
            message = f'{message}; inactive: motors disabled'
            level = 'warn' if level == 'ok' else level
        self.diag.publish(_LEVELS[level], message, values)

    def on_exit(self) -> None:
        """Disable the motors (best effort) and close the port."""
        self._close()
        self.diag.publish_final('shut down: motors disabled, port closed')


def load_link_key(path: str, allow_demo_keys: bool = True) -> bytes | None:
    """The link key of ``link_key_file`` (None if empty: the demo key); StartupError if bad,
    or if empty and ``allow_demo_keys`` is false."""
    if not path:
        if not allow_demo_keys:
            raise StartupError(keys.demo_key_refused('link_key_file'))
        return None
    try:
        return keys.load_key(path)
    except keys.KeyFileError as exc:
        raise StartupError(f'parameter \'link_key_file\': {exc}') from None


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol serial_bridge_node``."""
    return run_node(SerialBridgeNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
