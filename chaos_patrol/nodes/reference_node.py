"""reference_node: publishes the secure chaotic reference path with a short preview.

A managed (lifecycle) node. Publishes (all names relative, so the graph runs under a
namespace):

* ``reference/path`` (nav_msgs/Path): the preview, poses stamped with their future times;
* ``reference/point`` (geometry_msgs/PointStamped): the reference point now;
* ``reference/mode`` (std_msgs/Int32): the active switching mode;
* ``reference/switching_signal`` (std_msgs/Float64): only with the public demo key and
  ``publish_switching_signal``, for plots;
* ``reference/markers`` (visualization_msgs/MarkerArray, 2 Hz): the preview and the patrol
  area, for RViz and Foxglove;
* ``/diagnostics``: the patrol state (``patrolling``, ``paused``, ``stopped``, ``waiting for the
  robot's pose``) and the lifecycle state.

Lifecycle: *configure* reads the key file and checks the generator; *activate* starts a patrol
(t = 0 when the robot's pose in ``frame_id`` is known, from that pose); *deactivate* stops
publishing, so the controller brings the robot to a stop. With ``autostart`` (default) the
node configures and activates itself. The operator's services (std_srvs/Trigger) while active:
``patrol/start`` (a new path from the robot's pose, or continue a paused one), ``patrol/pause``
(the reference holds where it is; the path's clock stops), ``patrol/resume`` and
``patrol/stop`` (no reference: the controller commands zero).

It subscribes ``odom`` and, for a path in ``map``, the localised ``pose``
(:class:`chaos_patrol.nodes.common.RobotPose`): the path starts where the robot is, so a
restarted reference_node continues from the robot's position instead of snapping back to the
dock. Every start draws a fresh start nonce (``os.urandom``) into the key derivation, so no two
starts with one key share a path. With mapped guidance every later pose tells the path whether
the robot follows or is blocked; ``/diagnostics`` then says ``blocked`` and ``re-planned``
(docs/maps.md).

The patrol map of mapped guidance is ``reference.map.yaml_file`` or, with
``reference.map.use_map_topic``, the ``map`` topic (nav_msgs/OccupancyGrid, transient local,
reliable, as map_server and SLAM nodes publish it); the path starts once map and pose are known.
A map in another frame than the path's, or with bad fields, is refused with an error naming
them. A new map is prepared on a worker thread (the path goes on meanwhile) and then takes
effect: the rest of the current leg is re-planned on it (the samples already handed out, at
most the preview ahead, stay).

With mapped guidance it also subscribes the eight ``ir/<sensor>`` ranges (sensor_msgs/Range):
placed from the localised pose, hits that the map does not explain block cells for a while,
and the path plans round them before the robot gets there (docs/maps.md, "Obstacles the map
lacks").

With ``governor.enabled`` (default) the path's clock is the progress governor's
(:mod:`chaos_patrol.governor`): when the robot falls behind (a weak wheel, a slope, a blocked
corridor) the reference slows down along its own path, and stops if the robot's pose is
lost, instead of running away from it. ``/diagnostics`` reports the path rate and the robot's
lag.

The secret key is read from the file named by ``key_file``; neither the key nor anything derived
from it (initial conditions, table, chaotic states) is logged, published or declared.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FuturesTimeout
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Range
from std_msgs.msg import Float64, Int32
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from chaos_patrol import keys
from chaos_patrol.config import ConfigError, param
from chaos_patrol.frames import prefixed
from chaos_patrol.governor import GovernorConfig, ProgressGovernor, buffer_path
from chaos_patrol.maps import OccupancyMap
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, RobotPose, StartupError,
                                       autostart, graph_exposure, lifecycle_state, line_marker,
                                       path_msg, quaternion_to_yaw, run_node)
from chaos_patrol.patrol import PatrolState
from chaos_patrol.planning import PlanningGrid, prepare
from chaos_patrol.ranging import SENSOR_NAMES
from chaos_patrol.reference import (ReferenceBuffer, ReferenceConfig, SecureReference,
                                    calibrate, load_patrol_map)

#: Longest preview the node publishes: a controller needs a horizon, not the future path.
MAX_PREVIEW_S = 2.0
#: IR readings older than this are not placed on the map [s].
IR_MAX_AGE_S = 0.25


@dataclass(frozen=True)
class ReferenceNodeConfig:
    """Parameters of reference_node (the generator's own are in the ``reference`` section)."""

    key_file: str = param('', 'path of the 256-bit secret key file (~ expands); empty = '
                          'public demo key', read_only=True)
    allow_insecure_key_permissions: bool = param(False, 'accept a key file readable by group '
                                                 'or others', read_only=True)
    allow_demo_keys: bool = param(True, 'accept an empty key_file (the PUBLIC demo key); '
                                  'config/robot.yaml sets false', read_only=True)
    publish_rate_hz: float = param(20.0, 'rate of the preview and point messages [Hz]',
                                   low=0.5, high=200.0, read_only=True)
    preview_horizon_s: float = param(1.0, 'how far ahead the published preview reaches [s]',
                                     low=0.0, high=MAX_PREVIEW_S)
    preview_step_s: float = param(0.02, 'spacing of the preview poses [s]',
                                  low=0.005, high=1.0)
    frame_id: str = param('map', 'frame of the patrol area and the published path: map '
                          '(needs a localised pose on "pose") or the odometry frame',
                          read_only=True)
    frame_prefix: str = param('', "prefix of this robot's frames (e.g. robot1/); map is "
                              'shared', read_only=True)
    odom_frame_id: str = param('odom', 'frame of the odometry (prefixed)', read_only=True)
    map_frame_id: str = param('map', 'frame of the localised pose (not prefixed)',
                              read_only=True)
    start_at_robot_pose: bool = param(True, 'start the path where the robot is (its pose in '
                                      'frame_id); false: at reference.start_x_m/start_y_m',
                                      read_only=True)
    publish_switching_signal: bool = param(False, 'publish reference/switching_signal for '
                                           'plots; honoured only with the public demo key',
                                           read_only=True)
    governor: GovernorConfig = field(default_factory=GovernorConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)


class ReferenceNode(LifecycleNode):
    """Thin adapter around :class:`chaos_patrol.reference.SecureReference`."""

    def __init__(self, **kwargs):
        super().__init__('reference_node', **kwargs)
        self.params = ConfigParameters(self, ReferenceNodeConfig)
        c = self.params.config
        # map is shared by the robots; any other frame is this robot's own
        self.frame_id = c.frame_id if c.frame_id == c.map_frame_id else \
            prefixed(c.frame_prefix, c.frame_id)
        self._key: bytes | None = None
        self.demo_key = not c.key_file
        exposed = graph_exposure('the preview of the secret path (reference/path) and the '
                                 'operator services (patrol/stop, ...)')
        if exposed and not self.demo_key:
            self.get_logger().warning(exposed)
        self.startup_error: str | None = None
        self.buffer: ReferenceBuffer | None = None
        self.start = 0.0
        self.patrol = PatrolState()
        self.paused_at: float | None = None
        self.governor = ProgressGovernor(c.governor)
        self.last_tick: float | None = None
        self.active = False
        self.pub_path = self.create_publisher(Path, 'reference/path', 10)
        self.pub_point = self.create_publisher(PointStamped, 'reference/point', 10)
        self.pub_mode = self.create_publisher(Int32, 'reference/mode', 10)
        self.pub_markers = self.create_publisher(MarkerArray, 'reference/markers', 10)
        self.preview = np.empty((0, 2))
        self.pub_switch = None
        self.diag = Diagnostics(self)
        self.published = 0
        self.last_mode = -1
        self.last_state: str | None = None
        self.grid: OccupancyMap | None = None
        self._map_digest: bytes | None = None      # of the last map taken from the topic
        self._map_wanted: bytes | None = None      # of the newest one being prepared
        self._map_jobs: deque = deque()            # (digest, future) in arrival order
        self._map_worker = ThreadPoolExecutor(1, thread_name_prefix='map')
        self.prepared: PlanningGrid | None = None
        r = c.reference
        if r.guidance == 'mapped' and r.map.use_map_topic:
            # as Nav2's map_server publishes it: latched (transient local), reliable
            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                 reliability=ReliabilityPolicy.RELIABLE)
            self.sub_map = self.create_subscription(OccupancyGrid, 'map', self.on_map, latched)
        self.ranges = np.full(len(SENSOR_NAMES), np.nan)
        self.ranges_time = np.full(len(SENSOR_NAMES), -np.inf)
        self.max_ranges = np.full(len(SENSOR_NAMES), np.nan)   # each sensor's, from its msgs
        self.ranges_new = False
        if r.guidance == 'mapped':
            for i, name in enumerate(SENSOR_NAMES):
                self.create_subscription(Range, f'ir/{name}',
                                         lambda msg, i=i: self.on_range(i, msg),
                                         qos_profile_sensor_data)
        self.robot = RobotPose(self, prefixed(c.frame_prefix, c.odom_frame_id),
                               c.map_frame_id, self.on_robot_pose)
        for name in ('start', 'pause', 'resume', 'stop'):
            self.create_service(Trigger, f'patrol/{name}',
                                lambda req, resp, n=name: self.on_operator(n, resp))
        self.timer = self.create_timer(1.0 / c.publish_rate_hz, self.on_timer)
        self.diag_timer = self.create_timer(1.0, self.on_diagnostics)
        self.marker_timer = self.create_timer(0.5, self.on_markers)
        autostart(self)

    def destroy_node(self) -> None:
        self._map_worker.shutdown(wait=False, cancel_futures=True)
        super().destroy_node()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state) -> TransitionCallbackReturn:
        """Read the key and check the generator configuration."""
        c = self.params.config
        try:
            self._key = self._load_key(c)
            t0 = time.monotonic()
            r = c.reference
            if r.guidance != 'mapped':
                SecureReference(r, self._key)   # checks; warms the calibration cache
            else:
                for name in r.systems:
                    calibrate(name)
                if not r.map.use_map_topic:
                    self.set_map(load_patrol_map(r))
        except (StartupError, ConfigError) as exc:
            self.startup_error = str(exc) if isinstance(exc, StartupError) else \
                f'reference: {exc}'
            self.get_logger().error(f'cannot configure: {self.startup_error}')
            self._key = None
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f'reference generator ready in {time.monotonic() - t0:.2f} s '
                               f'({len(c.reference.systems)} systems, '
                               f'{c.reference.n_modes} modes, {c.reference.guidance} '
                               'guidance)')
        if c.publish_switching_signal and self.demo_key:
            self.pub_switch = self.create_publisher(Float64, 'reference/switching_signal', 10)
        elif c.publish_switching_signal:
            self.get_logger().warning('publish_switching_signal ignored: with a secret key the '
                                      'chaotic state is never published')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        """Start a patrol: t = 0 when the robot's pose is known, from that pose."""
        self.active = True
        self.patrol = PatrolState()
        self.operator('start')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        """Stop publishing: the controller stops the robot on the stale reference."""
        self.operator('stop')
        self.active = False
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        """Forget the key."""
        self._key = None
        self.buffer = None
        return TransitionCallbackReturn.SUCCESS

    def _load_key(self, c: ReferenceNodeConfig) -> bytes:
        if not c.key_file:
            if not c.allow_demo_keys:
                raise StartupError(keys.demo_key_refused('key_file'))
            self.get_logger().warning(keys.DEMO_KEY_WARNING)
            return keys.DEMO_KEY
        try:
            return keys.load_key(c.key_file, c.allow_insecure_key_permissions)
        except keys.KeyFileError as exc:
            raise StartupError(str(exc)) from None

    # ------------------------------------------------------------------ operator
    def on_operator(self, name: str, response):
        """patrol/<name> service: apply the operator's command."""
        if not self.active:
            response.success = False
            response.message = f'not active (lifecycle state {lifecycle_state(self)})'
            return response
        response.success, response.message = self.operator(name)
        return response

    def operator(self, name: str) -> tuple[bool, str]:
        """Apply start / pause / resume / stop to the patrol; return (accepted, message)."""
        before = self.patrol.state
        ok, message = self.patrol.command(name)
        if not ok:
            return ok, message
        now = self.now_s()
        if before == 'paused' and self.patrol.state == 'patrolling':
            self.start += now - self.paused_at      # the path's clock stood still
            self.paused_at = None
            self.last_tick = None                    # ... and so does the governed one
        elif self.patrol.state == 'paused':
            self.paused_at = now
        elif self.patrol.state == 'patrolling':
            self.buffer = None                       # a new path from the robot's pose
            if not self.params.config.start_at_robot_pose:
                r = self.params.config.reference
                self.begin((r.start_x_m, r.start_y_m))
            else:
                self.on_robot_pose()
        elif self.patrol.state == 'stopped':
            self.buffer = None
        self.get_logger().info(f'patrol {message}')
        self.on_diagnostics()
        return ok, message

    # ------------------------------------------------------------------ path
    def now_s(self) -> float:
        """Node clock [s]."""
        return self.get_clock().now().nanoseconds * 1e-9

    def set_map(self, grid: OccupancyMap, prepared: PlanningGrid | None = None) -> None:
        """Use ``grid`` (zones and keep-out applied) as the patrol map."""
        r = self.params.config.reference
        self.grid = grid
        self.prepared = prepared if prepared is not None else \
            PlanningGrid(grid, r.map.inflation_m, r.mapped.lattice_m)
        self.get_logger().info(f'patrol map {grid.name!r}: {grid.shape[1]} x {grid.shape[0]} '
                               f'cells of {grid.resolution} m, {len(grid.targets)} targets')

    def on_map(self, msg: OccupancyGrid) -> None:
        """A map from the ``map`` topic (map_server, SLAM): the patrol area from now on; the
        rest of the current leg is re-planned on it as soon as it is prepared.

        Preparing a large map (the inflation and the planning lattice) takes up to a second:
        it runs on a worker thread, and the timer applies the result, so the path goes on
        being published meanwhile. Of maps that come faster than that, the newest wins.
        """
        r = self.params.config.reference
        if msg.header.frame_id != self.frame_id:
            self.get_logger().error(f'map topic: header.frame_id {msg.header.frame_id!r} is not '
                                    f'the path\'s frame {self.frame_id!r} (frame_id): map '
                                    'ignored', throttle_duration_sec=5.0)
            return
        info, o = msg.info, msg.info.origin
        # SLAM nodes republish an unchanged map every few seconds: preparing it again would
        # cost the worker a second and re-plan for nothing
        data = np.asarray(msg.data, dtype=np.int8)
        digest = hashlib.blake2b(repr((info.width, info.height, info.resolution,
                                       o.position.x, o.position.y, o.orientation.z,
                                       o.orientation.w)).encode(), digest_size=16)
        digest.update(data.tobytes())
        digest = digest.digest()
        if digest == self._map_wanted or (digest == self._map_digest and
                                          self._map_wanted is None):
            return
        if digest == self._map_digest:
            self._map_wanted = None            # back to the map in use: drop the pending ones
            return
        try:
            grid = OccupancyMap.from_grid(info.width, info.height, info.resolution,
                                          (o.position.x, o.position.y,
                                           quaternion_to_yaw(o.orientation)), data,
                                          name='map topic')
        except ConfigError as exc:
            self.get_logger().error(f'map topic: {exc}; map ignored', throttle_duration_sec=5.0)
            return
        self._map_wanted = digest
        self._map_jobs.append((digest, self._map_worker.submit(self._prepare_map, r, grid)))

    @staticmethod
    def _prepare_map(r: ReferenceConfig, grid: OccupancyMap):
        """Worker thread: the patrol map (zones and keep-out applied) and its planning grid."""
        grid = load_patrol_map(r, grid)
        return grid, prepare(grid, r.map.inflation_m, r.mapped.lattice_m)

    def take_prepared_maps(self) -> None:
        """Apply the newest map the worker has finished (the timer calls this)."""
        while self._map_jobs and self._map_jobs[0][1].done():
            digest, job = self._map_jobs.popleft()
            try:
                grid, prepared = job.result()
            except Exception as exc:   # noqa: BLE001 - a bad map must not stop the node
                why = str(exc) if isinstance(exc, ConfigError) else f'cannot prepare it: {exc!r}'
                self.get_logger().error(f'map topic: {why}; map ignored',
                                        throttle_duration_sec=5.0)
                if digest == self._map_wanted:
                    self._map_wanted = None
                continue
            if digest != self._map_wanted:
                continue                      # a newer map is on its way
            self._map_wanted = None
            self.apply_map(grid, prepared, digest)

    def apply_map(self, grid: OccupancyMap, prepared: PlanningGrid, digest: bytes) -> None:
        """Patrol ``grid`` from now on: the current path re-plans on it, or one starts."""
        if self.buffer is not None:
            try:
                self.buffer.generator.guidance.set_map(grid, prepared)
            except ConfigError as exc:
                self.get_logger().warning(f'{exc}: a new path starts from the robot')
                self.buffer = None
        self.set_map(grid, prepared)
        self._map_digest = digest
        if self.buffer is None and self.patrol.state == 'patrolling':
            if self.params.config.start_at_robot_pose:
                self.on_robot_pose()
            else:
                r = self.params.config.reference
                self.begin((r.start_x_m, r.start_y_m))

    def wait_for_map(self, timeout_s: float) -> bool:
        """Block until every map received so far is prepared and applied (for tests and
        tools that drive the node without spinning it); False on timeout."""
        end = time.monotonic() + timeout_s
        for _, job in list(self._map_jobs):
            try:
                job.exception(timeout=max(0.0, end - time.monotonic()))
            except FuturesTimeout:
                return False
        self.take_prepared_maps()
        return not self._map_jobs

    def begin(self, pose) -> None:
        """Start a new path at ``pose`` (x, y[, yaw]) now, from a fresh start nonce."""
        c = self.params.config
        if c.reference.guidance == 'mapped' and self.grid is None:
            return   # the map has not come yet: on_map starts the path
        try:
            generator = SecureReference(c.reference, self._key, keys.new_start_nonce(),
                                        tuple(float(v) for v in pose), grid=self.grid,
                                        prepared=self.prepared)
        except ConfigError as exc:
            self.get_logger().error(f'cannot start the path: {exc}', throttle_duration_sec=5.0)
            return
        self.buffer = ReferenceBuffer(generator,
                                      keep_s=c.governor.search_back_s + MAX_PREVIEW_S + 1.0)
        position = pose
        self.start = self.now_s()
        self.governor = ProgressGovernor(c.governor)
        self.last_tick = None
        self.get_logger().info(f'patrol path starts at ({position[0]:.2f}, {position[1]:.2f}) '
                               f'in {self.frame_id}')

    def on_robot_pose(self) -> None:
        """A new robot pose: it starts a path that waits for it, then tells the path how
        the robot follows (mapped guidance holds and re-plans for a blocked robot)."""
        if self.patrol.state != 'patrolling' or self.paused_at is not None:
            return
        pose, _ = self.robot.in_frame(self.frame_id)
        if pose is None or not np.all(np.isfinite(pose)):
            return
        if self.buffer is None:
            if self.params.config.start_at_robot_pose:
                self.begin(pose)
            return
        now = self.now_s()
        _, pts = self.buffer.window(self.path_time(now), 0.0, 1.0)
        lag = float(np.hypot(pts[0, 0] - pose[0], pts[0, 1] - pose[1]))
        # the governor slows the path for a robot that lags, so a blocked robot shows as a
        # held-back path rather than as distance
        held_back = self.params.config.governor.enabled and self.governor.target_rate < 0.5
        self.buffer.generator.observe(now - self.start, pose, lag, held_back=held_back)
        if self.ranges_new:
            self.ranges_new = False
            fresh = now - self.ranges_time <= IR_MAX_AGE_S
            self.buffer.generator.sense(now - self.start, pose,
                                        np.where(fresh, self.ranges, np.nan),
                                        self.max_ranges)

    def on_range(self, index: int, msg: Range) -> None:
        """One IR reading (REP 117: +inf nothing, -inf too near); placed at the next pose."""
        self.ranges[index] = msg.range
        # what +inf means (nothing up to here); a bad value vouches for nothing
        self.max_ranges[index] = msg.max_range if math.isfinite(msg.max_range) and \
            msg.max_range > 0.0 else np.nan
        self.ranges_time[index] = self.now_s()
        self.ranges_new = True

    def on_timer(self) -> None:
        """Publish the preview, the current point and the mode."""
        if self._map_jobs:
            self.take_prepared_maps()
        if self.buffer is None or self.patrol.state not in ('patrolling', 'paused'):
            return
        c = self.params.config
        now = self.get_clock().now()
        t_abs = now.nanoseconds * 1e-9
        if self.paused_at is not None:               # hold the point where it paused
            t = self.path_time(self.paused_at)
            _, held = self.buffer.window(t, 0.0, c.preview_step_s)
            times = t_abs + c.preview_step_s * np.arange(
                int(round(c.preview_horizon_s / c.preview_step_s)) + 1)
            pts = np.repeat(held[:1], len(times), axis=0)
        elif c.governor.enabled:                     # slowed by the robot's progress
            gov = self.governor
            pose, _ = self.robot.in_frame(self.frame_id)
            gov.observe(None if pose is None else pose[:2],
                        buffer_path(self.buffer, gov.search_times()))
            n = int(round(c.preview_horizon_s / c.preview_step_s)) + 1
            t = gov.path_time_s
            pts = buffer_path(self.buffer, gov.preview_times(n, c.preview_step_s))
            times = t_abs + c.preview_step_s * np.arange(n)
            if self.last_tick is not None:
                gov.advance(t_abs - self.last_tick)
            self.last_tick = t_abs
        else:
            t = t_abs - self.start
            times, pts = self.buffer.window(t, c.preview_horizon_s, c.preview_step_s)
            times = times + self.start
        stamp = now.to_msg()
        self.pub_path.publish(path_msg(stamp, self.frame_id, times, pts))
        self.preview = pts
        point = PointStamped()
        point.header.stamp = stamp
        point.header.frame_id = self.frame_id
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
                self.get_logger().info(f'path {state} at t = {t:.1f} s')
                self.on_diagnostics()

    def path_time(self, now: float) -> float:
        """The path time at node time ``now``: governed, or the time since the start [s]."""
        if self.params.config.governor.enabled:
            return self.governor.path_time_s
        return now - self.start

    def on_markers(self) -> None:
        """The patrol area and the current preview as markers."""
        r = self.params.config.reference
        stamp = self.get_clock().now().to_msg()
        lo, hi = r.margin_m, (r.area_width_m - r.margin_m, r.area_height_m - r.margin_m)
        area = [(0.0, 0.0), (r.area_width_m, 0.0), (r.area_width_m, r.area_height_m),
                (0.0, r.area_height_m)]
        inner = [(lo, lo), (hi[0], lo), hi, (lo, hi[1])]
        markers = [line_marker(stamp, self.frame_id, 'patrol_area', area, (0.2, 0.4, 1.0, 1.0),
                               closed=True),
                   line_marker(stamp, self.frame_id, 'patrol_area', inner,
                               (0.2, 0.4, 1.0, 0.4), closed=True, ident=1, width=0.01)]
        if len(self.preview) >= 2 and self.patrol.state in ('patrolling', 'paused'):
            markers.append(line_marker(stamp, self.frame_id, 'reference_preview', self.preview,
                                       (0.1, 0.9, 0.2, 1.0), width=0.05))
        self.pub_markers.publish(MarkerArray(markers=markers))

    def on_diagnostics(self) -> None:
        """Report the patrol and lifecycle state (never anything secret)."""
        state = self.patrol.state if self.active else lifecycle_state(self)
        level = Diagnostics.OK
        message = state
        guidance = {} if self.buffer is None else self.buffer.generator.guidance.status()
        path_state = guidance.get('guidance_state', 'patrolling')
        if self.active and state == 'patrolling' and self.buffer is None:
            _, why = self.robot.in_frame(self.frame_id)
            level, message = Diagnostics.WARN, f"waiting for the robot's pose: {why}"
            if self.params.config.reference.guidance == 'mapped' and self.grid is None:
                message = 'waiting for the map on map'
        elif state == 'patrolling' and path_state == 'blocked':
            level, message = Diagnostics.WARN, 'blocked: the path holds for the robot'
        elif state == 'patrolling' and path_state == 're-planned':
            level, message = (Diagnostics.WARN, 're-planned: a new route from the robot '
                              'around the blocked cells')
        elif state != 'patrolling':
            level = Diagnostics.WARN
            message = {'paused': 'paused by the operator: holding',
                       'stopped': 'stopped by the operator: no reference',
                       'idle': 'idle'}.get(state, f'not patrolling ({state})')
        if self.demo_key:
            level = max(level, Diagnostics.WARN)
            message += '; public demo key in use'
        self.diag.publish(level, message, {'patrol_state': state, 'mode': self.last_mode,
                                           'lifecycle_state': lifecycle_state(self),
                                           'messages_published': self.published,
                                           'frame_id': self.frame_id,
                                           'path_rate': round(self.governor.rate, 3),
                                           'robot_lag_s': round(self.governor.lag_s, 3),
                                           **guidance})

    def on_exit(self) -> None:
        """Say that the reference ends: the controller stops when its preview goes stale."""
        self.timer.cancel()
        self.diag.publish_final('shut down: no reference', {'messages_published': self.published})


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol reference_node``."""
    return run_node(ReferenceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
