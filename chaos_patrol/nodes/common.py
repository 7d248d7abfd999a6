"""Shared rclpy plumbing: parameters from config dataclasses, diagnostics, message conversion.

This is the one place where arrays become messages and back, and where config dataclasses
(:mod:`chaos_patrol.config`) become declared ROS parameters.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Callable, Type, TypeVar

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Quaternion, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException, ParameterUninitializedException)
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, Range

from chaos_patrol import config as cfg

T = TypeVar('T')

_ROS_TYPES = {bool: Parameter.Type.BOOL, int: Parameter.Type.INTEGER,
              float: Parameter.Type.DOUBLE, str: Parameter.Type.STRING}
_ROS_ARRAY_TYPES = {bool: Parameter.Type.BOOL_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
                    float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


class StartupError(RuntimeError):
    """A node cannot start (bad parameter, unreadable key, ...); the message says why."""


def _descriptor(name: str, f: dataclasses.Field) -> ParameterDescriptor:
    meta = f.metadata
    kind = cfg.field_kind(f)
    desc = ParameterDescriptor(name=name, description=meta.get('description', ''),
                               read_only=bool(meta.get('read_only')))
    low, high = meta.get('low'), meta.get('high')
    if kind is float and low is not None and high is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                        to_value=float(high), step=0.0)]
    elif kind is int and low is not None and high is not None:
        desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
    if meta.get('choices'):
        desc.additional_constraints = 'one of: ' + ', '.join(map(str, meta['choices']))
    elif kind in (int, float) and (low is not None or high is not None):
        desc.additional_constraints = f'range [{low}, {high}]'
    return desc


def _walk(cls: type, prefix: str):
    """Yield (ros_name, field, path) for every scalar field, nested sections dotted."""
    for f in dataclasses.fields(cls):
        sub = cfg._nested_type(f)
        name = f'{prefix}{f.name}'
        if sub is not None:
            for item in _walk(sub, name + '.'):
                yield item
        else:
            yield name, f


def _ros_value(f: dataclasses.Field, value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


class ConfigParameters:
    """Declare a config dataclass as ROS parameters and keep the validated config current.

    One parameter per field (nested sections become ``section.field``) with a descriptor
    (description, range, read_only). An on-set callback, registered before declaring, checks
    each value with :func:`chaos_patrol.config.coerce` and the whole config's cross-field checks,
    and returns the reason on rejection; accepted changes are applied afterwards and
    ``on_change(new_config)`` is called.

    Parameters
    ----------
    node
        The node that owns the parameters.
    cls
        The config dataclass.
    prefix
        Name prefix for the parameters ('' for top level).
    on_change
        Called with the new config after an accepted runtime change.

    Raises
    ------
    StartupError
        If a start-up value (from a parameter file or ``-p``) is rejected; the message names
        the parameter, the value and the allowed range.
    """

    def __init__(self, node: Node, cls: Type[T], prefix: str = '',
                 on_change: Callable[[T], None] | None = None):
        self.node = node
        self.cls = cls
        self.on_change = on_change
        self._fields = {name: f for name, f in _walk(cls, prefix)}
        self._prefix = prefix
        self._values: dict[str, Any] = {}
        self._declared = False
        self._pending: T | None = None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        defaults = cfg.to_dict(cls())
        for name, f in self._fields.items():
            default = defaults
            for part in name[len(prefix):].split('.'):
                default = default[part]
            kind = cfg.field_kind(f)
            ptype = _ROS_ARRAY_TYPES[kind] if cfg.is_list_field(f) else _ROS_TYPES[kind]
            try:
                if isinstance(default, list) and not default:
                    node.declare_parameter(name, ptype, _descriptor(name, f))
                    try:
                        value = node.get_parameter(name).value
                    except ParameterUninitializedException:
                        value = []
                else:
                    value = node.declare_parameter(name, default, _descriptor(name, f)).value
            except InvalidParameterTypeException as exc:
                raise StartupError(f'parameter {name!r}: wrong type ({exc}); expected '
                                   f'{_type_word(f)}') from None
            except InvalidParameterValueException as exc:
                raise StartupError(f'parameter {name!r}: {exc}') from None
            except ParameterException as exc:
                raise StartupError(f'parameter {name!r}: {exc}') from None
            self._values[name] = cfg.coerce('', f, value)
        try:
            self.config: T = self._build(self._values)
        except cfg.ConfigError as exc:
            raise StartupError(f'parameters: {exc}') from None
        self._declared = True

    def _build(self, values: dict[str, Any]) -> T:
        plain = {k[len(self._prefix):]: v for k, v in values.items()}
        return cfg.build(self.cls, cfg.nest(plain), self._prefix.rstrip('.'))

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        mine = [p for p in params if p.name in self._fields]
        if not mine:
            return SetParametersResult(successful=True)
        values = dict(self._values)
        for p in mine:
            f = self._fields[p.name]
            value = p.value
            if value is None and cfg.is_list_field(f):
                value = []
            section = p.name.rpartition('.')[0]
            try:
                values[p.name] = cfg.coerce(section, f, value)
            except cfg.ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if self._declared:
            try:
                self._pending = self._build(values)
            except cfg.ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        self._candidate = values
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        if not any(p.name in self._fields for p in params) or not self._declared:
            return
        self._values = self._candidate
        if self._pending is not None:
            self.config, self._pending = self._pending, None
            if self.on_change is not None:
                self.on_change(self.config)


def _type_word(f: dataclasses.Field) -> str:
    kind = cfg.field_kind(f)
    word = {bool: 'true/false', int: 'an integer', float: 'a double (write 1.0, not 1)',
            str: 'a string'}[kind]
    return f'a list of {word}' if cfg.is_list_field(f) else word


class Diagnostics:
    """Publish one DiagnosticStatus of this node on the absolute ``/diagnostics`` topic."""

    OK = DiagnosticStatus.OK
    WARN = DiagnosticStatus.WARN
    ERROR = DiagnosticStatus.ERROR
    STALE = DiagnosticStatus.STALE

    def __init__(self, node: Node, hardware_id: str = 'chaos_patrol'):
        self.node = node
        self.hardware_id = hardware_id
        self.name = f'{node.get_namespace().rstrip("/")}/{node.get_name()}'.lstrip('/')
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)

    def publish(self, level: int, message: str, values: dict[str, Any] | None = None) -> None:
        """Publish the node's status with key/value details."""
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        status = DiagnosticStatus(level=level, name=self.name, message=message,
                                  hardware_id=self.hardware_id)
        status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
        msg.status = [status]
        self._pub.publish(msg)

    def publish_final(self, message: str, values: dict[str, Any] | None = None) -> None:
        """Publish the node's last status (level STALE: it will not be updated again).

        Waits until the matched subscribers acknowledged it, so an operator sees why the node
        went away.
        """
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        status = DiagnosticStatus(level=self.STALE, name=self.name, message=message,
                                  hardware_id=self.hardware_id)
        status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
        msg.status = [status]
        publish_final(self._pub, msg)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


# ---------------------------------------------------------------------- conversions
def stamp_to_s(stamp) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def s_to_stamp(t: float, msg_stamp) -> None:
    """Write seconds ``t`` into a builtin_interfaces/Time."""
    sec = math.floor(t)
    msg_stamp.sec = int(sec)
    msg_stamp.nanosec = int(round((t - sec) * 1e9)) % 1_000_000_000


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Planar yaw [rad] -> quaternion."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def quaternion_to_yaw(q: Quaternion) -> float:
    """Quaternion -> planar yaw [rad]."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odometry_msg(stamp, pose, twist, frame_id: str, child_frame_id: str,
                 position_var: float, heading_var: float, speed_var: float,
                 yaw_rate_var: float) -> Odometry:
    """Build nav_msgs/Odometry from pose (x, y, yaw) and body twist (v, w) with covariances.

    Unobserved components (z, roll, pitch, lateral speed) get a large variance.
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(pose[0])
    msg.pose.pose.position.y = float(pose[1])
    msg.pose.pose.orientation = yaw_to_quaternion(float(pose[2]))
    big = 1e6
    msg.pose.covariance = _diag6(position_var, position_var, big, big, big, heading_var)
    msg.twist.twist.linear.x = float(twist[0])
    msg.twist.twist.angular.z = float(twist[1])
    msg.twist.covariance = _diag6(speed_var, 1e-6, big, big, big, yaw_rate_var)
    return msg


def pose_msg(stamp, frame_id: str, pose, position_var: float, heading_var: float):
    """geometry_msgs/PoseWithCovarianceStamped of a planar pose (a localisation's output)."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose.pose.position.x = float(pose[0])
    msg.pose.pose.position.y = float(pose[1])
    msg.pose.pose.orientation = yaw_to_quaternion(float(pose[2]))
    msg.pose.covariance = _diag6(position_var, position_var, 1e6, 1e6, 1e6, heading_var)
    return msg


def imu_msg(stamp, frame_id: str, yaw_rate: float, yaw_rate_var: float):
    """sensor_msgs/Imu with the yaw rate only (orientation and acceleration marked unknown)."""
    msg = Imu()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.z = float(yaw_rate)
    msg.angular_velocity_covariance = [1e6, 0.0, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0,
                                       max(float(yaw_rate_var), 1e-9)]
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def range_msgs(stamp, names, values, field_of_view: float, min_range: float,
               max_range: float, frame_prefix: str = '') -> list:
    """One sensor_msgs/Range (INFRARED, frame ``[prefix]ir_<name>``, as in the URDF) per IR
    sensor reading [m]."""
    from chaos_patrol.frames import prefixed
    out = []
    for name, value in zip(names, values):
        msg = Range()
        msg.header.stamp = stamp
        msg.header.frame_id = prefixed(frame_prefix, f'ir_{name}')
        msg.radiation_type = Range.INFRARED
        msg.field_of_view = float(field_of_view)
        msg.min_range = float(min_range)
        msg.max_range = float(max_range)
        msg.range = float(value)
        out.append(msg)
    return out


def _diag6(*d: float) -> list[float]:
    cov = [0.0] * 36
    for i, v in enumerate(d):
        cov[7 * i] = float(max(v, 1e-9))
    return cov


def pose_from_odometry(msg: Odometry) -> tuple[np.ndarray, float]:
    """nav_msgs/Odometry -> (pose (3,), stamp [s])."""
    p = msg.pose.pose
    return (np.array([p.position.x, p.position.y, quaternion_to_yaw(p.orientation)]),
            stamp_to_s(msg.header.stamp))


def occupancy_grid_msg(stamp, frame_id: str, grid) -> OccupancyGrid:
    """An :class:`~chaos_patrol.maps.OccupancyMap` as nav_msgs/OccupancyGrid (0 / 100)."""
    msg = OccupancyGrid()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.info.map_load_time = stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.height, msg.info.width = (int(v) for v in grid.shape)
    msg.info.origin.position.x, msg.info.origin.position.y = (float(v) for v in grid.origin[:2])
    msg.info.origin.orientation = yaw_to_quaternion(grid.origin[2])
    msg.data = grid.to_grid_data().tolist()
    return msg


def path_msg(stamp, frame_id: str, times, points) -> Path:
    """Reference preview (times (n,) [s], points (n, 2)) -> nav_msgs/Path with stamped poses."""
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    poses = []
    for t, (x, y) in zip(times, points):
        ps = PoseStamped()
        ps.header.frame_id = frame_id
        s_to_stamp(float(t), ps.header.stamp)
        ps.pose.position.x = float(x)
        ps.pose.position.y = float(y)
        ps.pose.orientation.w = 1.0
        poses.append(ps)
    msg.poses = poses
    return msg


def path_arrays(msg: Path) -> tuple[np.ndarray, np.ndarray]:
    """nav_msgs/Path -> (times (n,) [s], points (n, 2))."""
    n = len(msg.poses)
    times = np.empty(n)
    pts = np.empty((n, 2))
    for i, ps in enumerate(msg.poses):
        times[i] = stamp_to_s(ps.header.stamp)
        pts[i, 0] = ps.pose.position.x
        pts[i, 1] = ps.pose.position.y
    return times, pts


def twist_from_msg(msg) -> tuple[float, float]:
    """Twist or TwistStamped -> (v, w)."""
    t = msg.twist if isinstance(msg, TwistStamped) else msg
    return float(t.linear.x), float(t.angular.z)


def twist_msg(stamped: bool, stamp, frame_id: str, v: float, w: float):
    """(v, w) -> TwistStamped (or Twist)."""
    if stamped:
        msg = TwistStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = frame_id
        msg.twist.linear.x = float(v)
        msg.twist.angular.z = float(w)
        return msg
    msg = Twist()
    msg.linear.x = float(v)
    msg.angular.z = float(w)
    return msg


def cmd_vel_type(stamped: bool):
    """Message type of cmd_vel: TwistStamped (default) or Twist."""
    return TwistStamped if stamped else Twist


#: How long a node waits, at shutdown, for its last messages to be acknowledged [s].
FINAL_ACK_TIMEOUT_S = 0.5


def publish_final(publisher, msg, timeout_s: float = FINAL_ACK_TIMEOUT_S) -> bool:
    """Publish ``msg`` and wait until every matched reliable subscriber acknowledged it.

    Used for the last messages of a node (the zero command, the final status): destroying
    the node right after ``publish`` could drop a sample still in flight. Returns False if
    not all subscribers acknowledged within ``timeout_s``.
    """
    from rclpy.duration import Duration

    publisher.publish(msg)
    return publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9)))


class _StopRequest:
    """SIGINT/SIGTERM handler that only records the request.

    rclpy's own handler shuts the context down at once, before a node can publish its zero
    command; and a KeyboardInterrupt raised inside a message conversion surfaces as a
    ``RuntimeError`` from ``take_message``. This handler raises nothing: the spin loop sees the
    flag within one wait period and the node stops in order, its context still alive.
    """

    def __init__(self):
        import signal
        self.signum: int | None = None
        self._previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum, frame) -> None:
        self.signum = signum

    @property
    def requested(self) -> bool:
        """True once SIGINT or SIGTERM arrived."""
        return self.signum is not None

    def restore(self) -> None:
        """Put the previous handlers back."""
        import signal
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


#: Longest time the spin loop waits before it looks at the stop flag [s].
SPIN_PERIOD_S = 0.05


def run_node(factory: Callable[[], Node], args=None) -> int:
    """Run a node the ROS way: init, spin, orderly shutdown; report start-up errors clearly.

    SIGINT (Ctrl-C) and SIGTERM (``ros2 launch``, systemd) stop the spin loop; then, with the
    context still alive, the node's ``on_exit()`` runs (the controller publishes its zero
    command and waits for it to be acknowledged), the node is destroyed and the context shut
    down. Returns the process exit code: 0 after a signal, 2 for a start-up error such as a bad
    parameter, 1 if the node raised.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = _StopRequest()
    node = None
    code = 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        executor = SingleThreadedExecutor()
        node = factory()
        executor.add_node(node)
        while not stop.requested and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    except StartupError as exc:
        print(f'[chaos_patrol] cannot start: {exc}', file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if node is not None:
                leave = getattr(node, 'on_exit', None)
                if leave is not None and rclpy.ok():
                    leave()
                node.destroy_node()
        finally:
            if rclpy.ok():
                rclpy.try_shutdown()
            stop.restore()
    return code


class OdomTf:
    """Broadcast planar transforms (map -> odom, odom -> base_link) on /tf when tf2_ros is
    installed; without it (the PyPI wheels) say so once and do nothing.

    The PyPI ROS wheels have no tf2_ros; a robot laptop with ROS from apt has it, and RViz
    needs the transform there.
    """

    def __init__(self, node: Node, enabled: bool = True):
        self._broadcaster = None
        if not enabled:
            return
        try:
            from geometry_msgs.msg import TransformStamped
            from tf2_ros import TransformBroadcaster
        except ImportError:
            node.get_logger().info('tf2_ros is not installed: no transforms on /tf (install '
                                   'ros-jazzy-tf2-ros; the nodes themselves do not need it)')
            return
        self._msg_type = TransformStamped
        self._broadcaster = TransformBroadcaster(node)

    @property
    def available(self) -> bool:
        """True if transforms are being broadcast."""
        return self._broadcaster is not None

    def send(self, stamp, pose, frame_id: str, child_frame_id: str) -> None:
        """Broadcast the planar pose (x, y, yaw) as frame_id -> child_frame_id."""
        if self._broadcaster is None:
            return
        t = self._msg_type()
        t.header.stamp = stamp
        t.header.frame_id = frame_id
        t.child_frame_id = child_frame_id
        t.transform.translation.x = float(pose[0])
        t.transform.translation.y = float(pose[1])
        t.transform.rotation = yaw_to_quaternion(float(pose[2]))
        self._broadcaster.sendTransform(t)


class RobotPose:
    """The robot's pose in the patrol frame, from ``odom`` and (for ``map``) a localised pose.

    Subscribes ``odom`` (nav_msgs/Odometry, best-effort QoS so a sensor-data publisher
    connects too) and ``pose`` (geometry_msgs/PoseWithCovarianceStamped in ``map``: AMCL's
    ``amcl_pose``, a SLAM system's, or the simulated base's; remap it). A path in the odometry
    frame uses the odometry directly; a path in ``map`` uses the odometry carried through the
    ``map -> odom`` correction of :class:`chaos_patrol.frames.MapOdomTracker`. Messages in any
    other frame are dropped and counted, with a throttled warning naming both frames.
    """

    def __init__(self, node: Node, odom_frame_id: str, map_frame_id: str,
                 on_update: Callable[[], None] | None = None):
        from geometry_msgs.msg import PoseWithCovarianceStamped
        from rclpy.qos import qos_profile_sensor_data

        from chaos_patrol.frames import MapOdomTracker
        self.node = node
        self.odom_frame_id = odom_frame_id
        self.map_frame_id = map_frame_id
        self.on_update = on_update
        self.tracker = MapOdomTracker()
        self.odom_pose: np.ndarray | None = None
        self.odom_time = -math.inf         # node clock when the last odometry arrived
        self.frame_errors = 0
        self.last_frame_error = ''
        node.create_subscription(Odometry, 'odom', self._on_odom, qos_profile_sensor_data)
        node.create_subscription(PoseWithCovarianceStamped, 'pose', self._on_pose,
                                 qos_profile_sensor_data)

    def _frame_error(self, what: str, got: str, want: str) -> None:
        self.frame_errors += 1
        self.last_frame_error = f'{what} in frame {got!r}, expected {want!r}'
        self.node.get_logger().warning(f'dropping {self.last_frame_error}',
                                       throttle_duration_sec=5.0)

    def _on_odom(self, msg: Odometry) -> None:
        if msg.header.frame_id != self.odom_frame_id:
            self._frame_error('odom', msg.header.frame_id, self.odom_frame_id)
            return
        pose, stamp = pose_from_odometry(msg)
        if not np.all(np.isfinite(pose)):
            self.odom_pose = pose         # the controller stops on it
        else:
            self.odom_pose = pose
            self.tracker.add_odometry(stamp, pose)
        self.odom_time = self.node.get_clock().now().nanoseconds * 1e-9
        if self.on_update is not None:
            self.on_update()

    def _on_pose(self, msg) -> None:
        if msg.header.frame_id != self.map_frame_id:
            self._frame_error('pose', msg.header.frame_id, self.map_frame_id)
            return
        p = msg.pose.pose
        pose = np.array([p.position.x, p.position.y, quaternion_to_yaw(p.orientation)])
        if np.all(np.isfinite(pose)):
            self.tracker.add_localized(stamp_to_s(msg.header.stamp), pose)

    def in_frame(self, frame_id: str) -> tuple[np.ndarray | None, str | None]:
        """(pose, None) in ``frame_id``, or (None, why not)."""
        if self.odom_pose is None:
            return None, 'waiting for odometry'
        if frame_id == self.odom_frame_id:
            return self.odom_pose, None
        if frame_id == self.map_frame_id:
            if not np.all(np.isfinite(self.odom_pose)):
                return self.odom_pose, None
            pose = self.tracker.pose_in_map()
            if pose is None:
                return None, f'waiting for localisation (a pose in {self.map_frame_id!r})'
            return pose, None
        return None, (f'the path is in frame {frame_id!r}, the robot in '
                      f'{self.odom_frame_id!r} and {self.map_frame_id!r}')


def graph_exposure(what: str, env=None) -> str | None:
    """A warning if this process's topics and services reach other machines, else None.

    ``what`` says what is then exposed. The ROS graph of the patrol carries things an adversary
    must not get (the preview of the secret path) or must not give (velocity commands, the
    operator services), and DDS discovers every participant on the subnet by default (Jazzy's
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` unset = SUBNET). Quiet when discovery is limited to this
    machine (LOCALHOST or OFF, or the older ``ROS_LOCALHOST_ONLY=1``) or SROS2 enforces
    authentication and encryption.
    """
    env = os.environ if env is None else env
    if env.get('ROS_SECURITY_ENABLE', '').lower() == 'true' and \
            env.get('ROS_SECURITY_STRATEGY', '').lower() == 'enforce':
        return None
    scope = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').strip().upper()
    if scope in ('LOCALHOST', 'OFF'):
        return None
    if scope in ('', 'SYSTEM_DEFAULT') and env.get('ROS_LOCALHOST_ONLY', '') == '1':
        return None
    shown = scope if scope not in ('', 'SYSTEM_DEFAULT') else 'SUBNET (the default)'
    return (f'ROS discovery range is {shown}: {what} reach every machine on this network. On '
            'the robot set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (add ROS_STATIC_PEERS for '
            'a chosen operator machine), or enable SROS2 (ROS_SECURITY_ENABLE=true, '
            'ROS_SECURITY_STRATEGY=Enforce)')


def lifecycle_state(node) -> str:
    """Label of a lifecycle node's current state (``unconfigured``, ``inactive``, ...)."""
    return node._state_machine.current_state[1]


def autostart(node, default: bool = True) -> None:
    """Declare ``autostart`` and, if true, configure and activate the lifecycle node now.

    With ``autostart: false`` the node waits, unconfigured, for a lifecycle manager
    (``ros2 lifecycle set <node> configure``, Nav2's lifecycle_manager, a launch event).

    Raises
    ------
    StartupError
        If configuring or activating fails; the node's ``startup_error`` says why.
    """
    from rclpy.lifecycle import TransitionCallbackReturn

    value = node.declare_parameter('autostart', default, ParameterDescriptor(
        name='autostart', read_only=True,
        description='configure and activate at start-up (false: wait for a lifecycle '
                    'manager)')).value
    if not value:
        return
    for step in (node.trigger_configure, node.trigger_activate):
        if step() != TransitionCallbackReturn.SUCCESS:
            raise StartupError(getattr(node, 'startup_error', None) or
                               f'{step.__name__[8:]} failed')


# ---------------------------------------------------------------------- markers (RViz, Foxglove)
def _marker(stamp, frame_id: str, ns: str, ident: int, kind: int, rgba, width: float = 0.03):
    from visualization_msgs.msg import Marker
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = float(width)
    m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in rgba)
    return m


def line_marker(stamp, frame_id: str, ns: str, points, rgba, closed: bool = False,
                ident: int = 0, width: float = 0.03):
    """A LINE_STRIP marker through ``points`` (n, 2) at z = 0."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker
    m = _marker(stamp, frame_id, ns, ident, Marker.LINE_STRIP, rgba, width)
    pts = [Point(x=float(x), y=float(y), z=0.0) for x, y in points]
    m.points = pts + pts[:1] if closed else pts
    return m


def obstacle_markers(stamp, frame_id: str, circles, boxes, height: float = 0.3) -> list:
    """CYLINDER markers for circles (cx, cy, r) and CUBE markers for boxes (x0, y0, x1, y1)."""
    from visualization_msgs.msg import Marker
    out = []
    for i, (cx, cy, r) in enumerate(circles):
        m = _marker(stamp, frame_id, 'obstacles', i, Marker.CYLINDER, (0.8, 0.3, 0.1, 0.8))
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(cx), float(cy), height / 2
        m.scale.x = m.scale.y = 2.0 * float(r)
        m.scale.z = height
        out.append(m)
    for j, (x0, y0, x1, y1) in enumerate(boxes):
        m = _marker(stamp, frame_id, 'obstacles', len(out) + j, Marker.CUBE,
                    (0.8, 0.3, 0.1, 0.8))
        m.pose.position.x, m.pose.position.y = (x0 + x1) / 2.0, (y0 + y1) / 2.0
        m.pose.position.z = height / 2
        m.scale.x, m.scale.y, m.scale.z = float(x1 - x0), float(y1 - y0), height
        out.append(m)
    return out
