"""reference_node: publishes the secure chaotic reference path with a short preview.

Publishes (all names relative, so the graph runs under a namespace):

* ``reference/path`` (nav_msgs/Path): the preview, poses stamped with their future times;
* ``reference/point`` (geometry_msgs/PointStamped): the reference point now;
* ``reference/mode`` (std_msgs/Int32): the active switching mode;
* ``reference/switching_signal`` (std_msgs/Float64): only with the public demo key and
  ``publish_switching_signal``, for plots;
* ``/diagnostics``.

It subscribes ``odom`` (nav_msgs/Odometry, in ``frame_id``): the path starts where the robot
is, so a restarted reference_node continues from the robot's position instead of snapping
back to the dock. Every start draws a fresh start nonce (``os.urandom``) into the key
derivation, so no two starts with one key share a path. With mapped guidance every later pose
tells the path whether the robot follows or is blocked (docs/maps.md).

The patrol map of mapped guidance is ``reference.map.yaml_file`` or, with
``reference.map.use_map_topic``, the ``map`` topic (nav_msgs/OccupancyGrid, transient local,
as map_server and SLAM nodes publish it); the path starts once map and pose are known, and a
new map applies from the next start.

The secret key is read from the file named by ``key_file``; neither the key nor anything derived
from it (initial conditions, table, chaotic states) is logged, published or declared.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Float64, Int32

from chaos_patrol import keys
from chaos_patrol.config import ConfigError, param
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, StartupError, path_msg,
                                       pose_from_odometry, quaternion_to_yaw, run_node)
from chaos_patrol.maps import OccupancyMap
from chaos_patrol.planning import PlanningGrid
from chaos_patrol.reference import (ReferenceBuffer, ReferenceConfig, SecureReference,
                                    calibrate, load_patrol_map)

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
    frame_id: str = param('odom', 'frame of the published path', read_only=True)
    start_at_robot_pose: bool = param(True, 'start the path where the robot is (the first '
                                      'pose on odom, in frame_id); false: at '
                                      'reference.start_x_m/start_y_m at once', read_only=True)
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
        self._key = self._load_key(c)
        t0 = time.monotonic()
        self.grid: OccupancyMap | None = None
        self.prepared: PlanningGrid | None = None
        self.pending_pose = None
        r = c.reference
        try:  # checks the configuration and the map, and warms the calibration cache
            if r.guidance != 'mapped':
                SecureReference(r, self._key)
            else:
                for name in r.systems:
                    calibrate(name)
                if not r.map.use_map_topic:
                    self.set_map(load_patrol_map(r))
        except ConfigError as exc:
            raise StartupError(f'reference: {exc}') from None
        self.get_logger().info(f'reference generator ready in {time.monotonic() - t0:.2f} s '
                               f'({len(c.reference.systems)} systems, '
                               f'{c.reference.n_modes} modes, {c.reference.guidance} '
                               'guidance)')
        self.buffer: ReferenceBuffer | None = None
        self.start = 0.0
        self.frame_warnings = 0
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
        self.published = 0
        self.last_mode = -1
        self.last_state = None
        # the first pose starts the path (start_at_robot_pose); every pose tells mapped
        # guidance whether the robot follows or is blocked
        self.sub_odom = self.create_subscription(Odometry, 'odom', self.on_odom,
                                                 qos_profile_sensor_data)
        if r.guidance == 'mapped' and r.map.use_map_topic:
            # as Nav2's map_server publishes it: latched (transient local), reliable
            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                 reliability=ReliabilityPolicy.RELIABLE)
            self.sub_map = self.create_subscription(OccupancyGrid, 'map', self.on_map, latched)
        if not c.start_at_robot_pose:
            self.pending_pose = (r.start_x_m, r.start_y_m)
            self._try_begin()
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

    def set_map(self, grid: OccupancyMap) -> None:
        """Use ``grid`` (zones and keep-out applied) as the patrol map from the next start."""
        r = self.params.config.reference
        self.grid = grid
        self.prepared = PlanningGrid(grid, r.map.inflation_m, r.mapped.lattice_m)
        self.get_logger().info(f'patrol map {grid.name!r}: {grid.shape[1]} x {grid.shape[0]} '
                               f'cells of {grid.resolution} m, {len(grid.targets)} targets')

    def on_map(self, msg: OccupancyGrid) -> None:
        """A map from the ``map`` topic (map_server, SLAM): the patrol area from now on."""
        c = self.params.config
        if msg.header.frame_id and msg.header.frame_id != c.frame_id:
            self.get_logger().warning(f'map is in frame {msg.header.frame_id!r}, the path in '
                                      f'{c.frame_id!r}: ignored', throttle_duration_sec=5.0)
            return
        info = msg.info
        o = info.origin
        try:
            grid = OccupancyMap.from_grid(info.width, info.height, info.resolution,
                                          (o.position.x, o.position.y,
                                           quaternion_to_yaw(o.orientation)), msg.data,
                                          name='map topic')
            grid = load_patrol_map(c.reference, grid)
            self.set_map(grid)
        except ConfigError as exc:
            self.get_logger().error(f'map topic: {exc}', throttle_duration_sec=5.0)
            return
        self._try_begin()

    def _try_begin(self) -> None:
        needs_map = self.params.config.reference.guidance == 'mapped'
        if self.buffer is None and self.pending_pose is not None and \
                (self.grid is not None or not needs_map):
            self.begin(self.pending_pose)

    def begin(self, pose) -> None:
        """Start a new path at ``pose`` (x, y[, yaw]) now, from a fresh start nonce."""
        c = self.params.config
        try:
            generator = SecureReference(c.reference, self._key, keys.new_start_nonce(),
                                        tuple(float(v) for v in pose), grid=self.grid,
                                        prepared=self.prepared)
        except ConfigError as exc:
            self.get_logger().error(f'cannot start the path: {exc}',
                                    throttle_duration_sec=5.0)
            return
        self.buffer = ReferenceBuffer(generator)
        position = pose[:2]
        self.start = self.get_clock().now().nanoseconds * 1e-9
        self.get_logger().info(f'patrol path starts at ({position[0]:.2f}, {position[1]:.2f}) '
                               f'in {c.frame_id}')

    def on_odom(self, msg: Odometry) -> None:
        """The first pose in frame_id starts the path there; later ones are feedback."""
        c = self.params.config
        if msg.header.frame_id != c.frame_id:
            self.frame_warnings += 1
            self.get_logger().warning(f'odom is in frame {msg.header.frame_id!r}, the path in '
                                      f'{c.frame_id!r}: ignored', throttle_duration_sec=5.0)
            return
        pose, _ = pose_from_odometry(msg)
        if not np.all(np.isfinite(pose)):
            return
        if self.buffer is None:
            if c.start_at_robot_pose:
                self.pending_pose = pose
                self._try_begin()
            return
        t = self.get_clock().now().nanoseconds * 1e-9 - self.start
        _, pts = self.buffer.window(t, 0.0, 1.0)
        lag = float(np.hypot(pts[0, 0] - pose[0], pts[0, 1] - pose[1]))
        self.buffer.generator.observe(t, pose, lag)

    def on_timer(self) -> None:
        """Publish the preview, the current point and the mode."""
        if self.buffer is None:
            return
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
        state = self.buffer.generator.guidance.status().get('guidance_state')
        if state != self.last_state:   # say blocked / re-planned at once, not within 1 s
            self.last_state = state
            if state is not None:
                self.get_logger().info(f'patrol {state} at t = {t:.1f} s')
                self.on_diagnostics()

    def on_diagnostics(self) -> None:
        """Report the generator state (never anything secret)."""
        status = {} if self.buffer is None else self.buffer.generator.guidance.status()
        state = status.get('guidance_state', 'patrolling')
        level = Diagnostics.WARN if self.demo_key or state != 'patrolling' else Diagnostics.OK
        message = 'public demo key in use' if self.demo_key else 'publishing'
        if state == 'blocked':
            message = 'blocked: the path holds for the robot'
        elif state == 're-planned':
            message = 're-planned: a new route from the robot around the blocked cells'
        if self.buffer is None:
            level, message = Diagnostics.WARN, "waiting for the robot's pose on odom"
            if self.pending_pose is not None:
                message = 'waiting for the map on map' if self.grid is None else \
                    'cannot start the path here (see the log)'
        self.diag.publish(level, message, {'mode': self.last_mode,
                                           'messages_published': self.published, **status})

    def on_shutdown(self) -> None:
        """Say that the reference ends: the controller stops when its preview goes stale."""
        self.timer.cancel()
        self.diag.publish_final('shut down: no reference', {'messages_published': self.published})


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol reference_node``."""
    return run_node(ReferenceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
