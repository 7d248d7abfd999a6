"""sim_base_node: the simulated patrol robot, a drop-in for serial_bridge_node.

Subscribes ``cmd_vel`` (TwistStamped, or Twist); publishes ``odom`` (nav_msgs/Odometry, frames
odom -> base_link), ``imu`` (sensor_msgs/Imu, yaw rate only), ``ir/<sensor>`` (sensor_msgs/Range,
INFRARED), ``ground_truth`` (nav_msgs/Odometry, noise-free) and ``/diagnostics``. Velocity
commands older than ``cmd_timeout_s`` stop the wheels.

The odometry pose is the true pose plus Gaussian noise (a localised pose, as the paper's
Example 3 assumes); the serial bridge integrates step counters and the gyro instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, Range

from chaos_patrol.config import param
from chaos_patrol.guard import GuardConfig, SafetyGuard
from chaos_patrol.nodes.common import (ConfigParameters, Diagnostics, OdomTf, cmd_vel_type,
                                       occupancy_grid_msg,
                                       imu_msg, odometry_msg, range_msgs, run_node,
                                       twist_from_msg)
from chaos_patrol.ranging import SENSOR_NAMES, SENSOR_YAWS, IRArray, RangingConfig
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
    odom_frame_id: str = param('odom', 'frame of the odometry', read_only=True)
    base_frame_id: str = param('base_link', 'frame of the robot body', read_only=True)
    publish_tf: bool = param(True, 'broadcast odom -> base_link on /tf (when tf2_ros is '
                             'installed)', read_only=True)
    publish_map: bool = param(False, 'publish the simulated world (ranging.map_yaml) on "map" '
                              'as map_server does (latched); off when a real map_server runs',
                              read_only=True)
    map_frame_id: str = param('odom', 'frame of the published map (the simulated pose is '
                              'already localised: map and odom coincide)', read_only=True)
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
        self.guard = SafetyGuard(c.guard, SENSOR_YAWS)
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
        self.create_timer(1.0, self.on_diagnostics)

    def now_s(self) -> float:
        """Node clock in seconds."""
        return self.get_clock().now().nanoseconds * 1e-9

    def on_config(self, config: SimBaseConfig) -> None:
        """Apply runtime changes of the guard (the robot's parameters are fixed per run)."""
        self.guard = SafetyGuard(config.guard, SENSOR_YAWS)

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
        measured = self.sim.measured_pose()
        self.pub_odom.publish(odometry_msg(
            stamp, measured, twist, c.odom_frame_id, c.base_frame_id,
            p.position_noise_m ** 2, p.heading_noise_rad ** 2, 1e-4, p.gyro_noise_rps ** 2))
        self.tf.send(stamp, measured, c.odom_frame_id, c.base_frame_id)
        self.pub_truth.publish(odometry_msg(stamp, self.sim.pose, twist, c.odom_frame_id,
                                            c.base_frame_id, 0.0, 0.0, 0.0, 0.0))
        self.pub_imu.publish(imu_msg(stamp, c.base_frame_id, self.sim.gyro_rate(),
                                     p.gyro_noise_rps ** 2))

    def on_ir(self) -> None:
        """Ray-cast and publish the eight IR ranges."""
        cfg = self.params.config.ranging
        self.ranges = self.ir.ranges(self.sim.pose)
        stamp = self.get_clock().now().to_msg()
        for pub, msg in zip(self.pub_ir, range_msgs(stamp, SENSOR_NAMES, self.ranges,
                                                    cfg.field_of_view_rad, cfg.min_range_m,
                                                    cfg.max_range_m)):
            pub.publish(msg)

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

    def on_shutdown(self) -> None:
        """Stop the simulated wheels and say so."""
        self.sim.stop()
        self.diag.publish_final('shut down: wheels stopped', {'sim_time_s': self.sim.t})


def main(args=None) -> int:
    """Entry point of ``ros2 run chaos_patrol sim_base_node``."""
    return run_node(SimBaseNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
