"""sim_base_node: the simulated patrol robot, a drop-in for serial_bridge_node.

Subscribes ``cmd_vel`` (TwistStamped, or Twist); publishes

* ``odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``): wheel odometry, continuous and
  drifting as a real one (REP 105), starting at (0, 0, 0) where the robot starts;
* ``pose`` (geometry_msgs/PoseWithCovarianceStamped in ``map``): the localised pose, the true
  pose plus Gaussian noise (what AMCL or a SLAM system gives on the robot), at
  ``localization_rate_hz``;
* ``imu`` (sensor_msgs/Imu, yaw rate only), ``ir/<sensor>`` (sensor_msgs/Range, INFRARED),
  ``ground_truth`` (nav_msgs/Odometry in ``map``, noise-free) and ``/diagnostics``;
* ``obstacles/markers`` (visualization_msgs/MarkerArray, 1 Hz): the simulated world's
  obstacles in ``map``;
* with ``publish_map``, ``map`` (nav_msgs/OccupancyGrid, transient local, as map_server
  publishes it): the world of ``ranging.map_yaml``;
* on ``/tf`` (when tf2_ros is installed) ``map -> odom`` from the localisation and
  ``odom -> base_link``.

The robot starts at ``initial_*`` in ``map``. Frame ids other than ``map`` get
``frame_prefix``. Velocity commands older than ``cmd_timeout_s`` stop the wheels. The IR
sensors are ray-cast on the map (``ranging.map_yaml``) and on the configured obstacles; a
footprint touching either is a collision, logged and counted on ``/diagnostics``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, Range
from visualization_msgs.msg import MarkerArray

from chaos_patrol.config import param
from chaos_patrol.frames import DeadReckoning, compose, inverse, prefixed
from chaos_patrol.guard import GuardConfig, SafetyGuard
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, OdomTf, cmd_vel_type,
                                       imu_msg, obstacle_markers, occupancy_grid_msg,
                                       odometry_msg, pose_msg,
                                       range_msgs, run_node, twist_from_msg)
from chaos_patrol.ranging import SENSOR_NAMES, SENSOR_XY, SENSOR_YAWS, IRArray, RangingConfig
from chaos_patrol.robot import DiffDriveSim, RobotParams


@dataclass(frozen=True)
class SimBaseConfig:
    """Parameters of sim_base_node."""

    rate_hz: float = param(100.0, 'simulation rate [Hz]', low=10.0, high=2000.0,
                           read_only=True)
    odom_rate_hz: float = param(50.0, 'odometry and IMU rate [Hz]', low=1.0, high=1000.0,
                                read_only=True)
    ir_rate_hz: float = param(20.0, 'IR range rate [Hz]', low=0.5, high=200.0, read_only=True)
    cmd_timeout_s: float = param(0.3, 'velocity commands older than this stop the wheels [s]',
                                 low=0.01, high=10.0)
    use_stamped_cmd_vel: bool = param(True, 'cmd_vel is TwistStamped (true) or Twist (false)',
                                      read_only=True)
    initial_x_m: float = param(1.0, 'initial x [m]', low=-1000.0, high=1000.0, read_only=True)
    initial_y_m: float = param(1.0, 'initial y [m]', low=-1000.0, high=1000.0, read_only=True)
    initial_yaw_rad: float = param(0.0, 'initial heading [rad]', low=-math.pi, high=math.pi,
                                   read_only=True)
    seed: int = param(1, 'seed of the sensor noise', low=0, high=2**31 - 1, read_only=True)
    localization_rate_hz: float = param(10.0, 'rate of the localised pose on "pose" [Hz]',
                                        low=0.1, high=100.0, read_only=True)
    odometry_speed_noise: float = param(0.02, 'relative noise of the wheel odometry speed',
                                        low=0.0, high=1.0, read_only=True)
    odometry_yaw_rate_noise_rps: float = param(0.01, 'noise of the wheel odometry yaw rate '
                                               '[rad/s]', low=0.0, high=1.0, read_only=True)
    odometry_scale_error: float = param(0.01, 'scale error of the wheel odometry '
                                        '(wheel radius), a slow drift', low=-0.2, high=0.2,
                                        read_only=True)
    frame_prefix: str = param('', "prefix of this robot's frames (e.g. robot1/); map is "
                              'shared', read_only=True)
    map_frame_id: str = param('map', 'frame of the localised pose and the ground truth',
                              read_only=True)
    odom_frame_id: str = param('odom', 'frame of the odometry (prefixed)', read_only=True)
    base_frame_id: str = param('base_link', 'frame of the robot body (prefixed)',
                               read_only=True)
    publish_tf: bool = param(True, 'broadcast map -> odom and odom -> base_link on /tf (when '
                             'tf2_ros is installed)', read_only=True)
    publish_map: bool = param(False, 'publish the simulated world (ranging.map_yaml) on "map" '
                              'as map_server does (latched); off when a real map_server runs',
                              read_only=True)
    robot: RobotParams = field(default_factory=RobotParams)
    ranging: RangingConfig = field(default_factory=RangingConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)


class SimBaseNode(Node):
    """Thin adapter around :class:`chaos_patrol.robot.DiffDriveSim`."""

    def __init__(self, **kwargs):
        super().__init__('sim_base_node', **kwargs)
        self.params = ConfigParameters(self, SimBaseConfig, on_change=self.on_config)
        c = self.params.config
        rng = np.random.default_rng(c.seed)
        self.sim = DiffDriveSim(c.robot, rng, (c.initial_x_m, c.initial_y_m, c.initial_yaw_rad))
        self.ir = IRArray(c.ranging, rng)
        self.odometry = DeadReckoning(rng, c.odometry_speed_noise,
                                      c.odometry_yaw_rate_noise_rps, c.odometry_scale_error)
        self.start_pose = self.sim.pose           # the odom frame's origin in map
        self.odom_frame = prefixed(c.frame_prefix, c.odom_frame_id)
        self.base_frame = prefixed(c.frame_prefix, c.base_frame_id)
        self.guard = SafetyGuard(c.guard, SENSOR_YAWS, SENSOR_XY)
        self.ranges = np.full(len(SENSOR_NAMES), np.inf)
        self.cmd = (0.0, 0.0)
        self.cmd_time = -math.inf
        self.timed_out = True
        self.timeouts = 0
        self.rejected = 0
        self.collisions = 0
        self.in_collision = False
        qos = QoSProfile(depth=1)
        self.create_subscription(cmd_vel_type(c.use_stamped_cmd_vel), 'cmd_vel', self.on_cmd,
                                 qos)
        self.pub_odom = self.create_publisher(Odometry, 'odom', 10)
        self.pub_truth = self.create_publisher(Odometry, 'ground_truth', 10)
        self.pub_imu = self.create_publisher(Imu, 'imu', 10)
        self.pub_pose = self.create_publisher(PoseWithCovarianceStamped, 'pose', 10)
        self.pub_markers = self.create_publisher(MarkerArray, 'obstacles/markers', 10)
        self.pub_ir = [self.create_publisher(Range, f'ir/{name}', 10) for name in SENSOR_NAMES]
        self.diag = Diagnostics(self)
        self.tf = OdomTf(self, c.publish_tf)
        if c.publish_map and self.ir.grid is not None:
            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                 reliability=ReliabilityPolicy.RELIABLE)
            self.pub_map = self.create_publisher(OccupancyGrid, 'map', latched)
            self.pub_map.publish(occupancy_grid_msg(self.get_clock().now().to_msg(),
                                                    c.map_frame_id, self.ir.grid))
        self.last_tick = self.now_s()
        self.create_timer(1.0 / c.rate_hz, self.on_sim)
        self.create_timer(1.0 / c.odom_rate_hz, self.on_odom)
        self.create_timer(1.0 / c.ir_rate_hz, self.on_ir)
        self.create_timer(1.0 / c.localization_rate_hz, self.on_localization)
        self.create_timer(1.0, self.on_diagnostics)
        self.create_timer(1.0, self.on_markers)

    def now_s(self) -> float:
        """Node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9

    def on_config(self, config: SimBaseConfig) -> None:
        """Apply runtime changes of the guard (the robot's parameters are fixed per run)."""
        self.guard = SafetyGuard(config.guard, SENSOR_YAWS, SENSOR_XY)

    def on_cmd(self, msg) -> None:
        """Latest velocity command; non-finite commands are rejected and counted."""
        v, w = twist_from_msg(msg)
        if not (math.isfinite(v) and math.isfinite(w)):
            self.rejected += 1
            return
        self.cmd = (v, w)
        self.cmd_time = self.now_s()

    def on_sim(self) -> None:
        """Advance the simulation by the elapsed time and apply the guarded command."""
        now = self.now_s()
        # follow the wall clock through timer jitter; a longer stall is not made up for
        dt = min(max(now - self.last_tick, 0.0), 0.25)
        self.last_tick = now
        stale = now - self.cmd_time > self.params.config.cmd_timeout_s
        if stale and not self.timed_out:
            self.timeouts += 1
            self.get_logger().warning('cmd_vel timed out: stopping the wheels')
        self.timed_out = stale
        v, w = (0.0, 0.0) if stale else self.cmd
        v, w = self.guard.filter(v, w, self.ranges)
        self.sim.set_twist(v, w)
        if dt > 0.0:
            self.sim.step(dt)
            twist = self.sim.twist
            self.odometry.step(float(twist[0]), float(twist[1]), dt)
        hit = self.ir.collides(self.sim.pose)
        if hit and not self.in_collision:
            self.collisions += 1
            self.get_logger().error(f'collision at ({self.sim.pose[0]:.2f}, '
                                    f'{self.sim.pose[1]:.2f}): the footprint touches an '
                                    'obstacle')
        self.in_collision = hit

    def on_odom(self) -> None:
        """Publish odometry, IMU and ground truth."""
        p = self.params.config.robot
        c = self.params.config
        stamp = self.get_clock().now().to_msg()
        twist = self.sim.twist
        odom = self.odometry.pose
        # odometry variance grows with the distance driven; a nominal figure is reported
        self.pub_odom.publish(odometry_msg(
            stamp, odom, twist, self.odom_frame, self.base_frame, 1e-4, 1e-3, 1e-4,
            p.gyro_noise_rps ** 2))
        self.tf.send(stamp, odom, self.odom_frame, self.base_frame)
        self.pub_truth.publish(odometry_msg(stamp, self.sim.pose, twist, c.map_frame_id,
                                            self.base_frame, 0.0, 0.0, 0.0, 0.0))
        self.pub_imu.publish(imu_msg(stamp, self.base_frame, self.sim.gyro_rate(),
                                     p.gyro_noise_rps ** 2))

    def on_localization(self) -> None:
        """Publish the localised pose in map and the map -> odom transform it implies."""
        p = self.params.config.robot
        c = self.params.config
        stamp = self.get_clock().now().to_msg()
        located = self.sim.measured_pose()
        self.pub_pose.publish(pose_msg(stamp, c.map_frame_id, located, p.position_noise_m ** 2,
                                       p.heading_noise_rad ** 2))
        self.tf.send(stamp, compose(located, inverse(self.odometry.pose)), c.map_frame_id,
                     self.odom_frame)

    def on_ir(self) -> None:
        """Ray-cast and publish the eight IR ranges."""
        cfg = self.params.config.ranging
        self.ranges = self.ir.ranges(self.sim.pose)
        stamp = self.get_clock().now().to_msg()
        for pub, msg in zip(self.pub_ir, range_msgs(stamp, SENSOR_NAMES, self.ranges,
                                                    cfg.field_of_view_rad, cfg.min_range_m,
                                                    cfg.max_range_m,
                                                    self.params.config.frame_prefix)):
            pub.publish(msg)

    def on_markers(self) -> None:
        """Publish the obstacles the IR sensors see."""
        cfg = self.params.config.ranging
        self.pub_markers.publish(MarkerArray(markers=obstacle_markers(
            self.get_clock().now().to_msg(), self.params.config.map_frame_id, cfg.circles(),
            cfg.boxes())))

    def on_diagnostics(self) -> None:
        """Report command health and the guard state."""
        values = {'cmd_timeouts': self.timeouts, 'rejected_cmds': self.rejected,
                  'guard': self.guard.state, 'sim_time_s': self.sim.t,
                  'collisions': self.collisions}
        if self.in_collision:
            self.diag.publish(Diagnostics.ERROR, 'collision: the footprint touches an '
                              'obstacle', values)
        elif self.timed_out:
            self.diag.publish(Diagnostics.WARN, 'no fresh cmd_vel: wheels stopped', values)
        elif self.guard.state != 'clear':
            self.diag.publish(Diagnostics.WARN, f'safety guard {self.guard.state}', values)
        else:
            self.diag.publish(Diagnostics.OK, 'driving', values)

    def on_exit(self) -> None:
        """Stop the simulated wheels and say so."""
        self.sim.stop()
        self.diag.publish_final('shut down: wheels stopped', {'sim_time_s': self.sim.t})


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol sim_base_node``."""
    return run_node(SimBaseNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
