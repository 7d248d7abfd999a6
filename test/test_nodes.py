"""Node tests: one node in-process with fakes; start-up parameter files in a subprocess."""

import math
import subprocess
import sys
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from chaos_patrol.bringup import ros_env
from chaos_patrol.nodes.common import StartupError, odometry_msg, path_msg

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning')


class Harness:
    """A node under test plus a fake peer node, spun by one executor in the same context."""

    def __init__(self, context, node):
        import rclpy
        self.node = node
        self.peer = rclpy.create_node('fake_peer', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self.executor.add_node(self.peer)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate, timeout=5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not predicate():
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


@pytest.fixture
def controller(rclpy_context):
    from chaos_patrol.nodes.controller_node import ControllerNode
    h = Harness(rclpy_context, ControllerNode(context=rclpy_context))
    h.cmds = []
    h.peer.create_subscription(TwistStamped, 'cmd_vel',
                               lambda m: h.cmds.append((m.twist.linear.x, m.twist.angular.z)),
                               10)
    h.odom = h.peer.create_publisher(Odometry, 'odom', 10)
    h.path = h.peer.create_publisher(Path, 'reference/path', 10)
    yield h
    h.close()


def _feed(h, pose, ref_offset=(0.5, 0.0), seconds=0.6):
    """Publish odometry at pose and a moving reference ahead of it for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = h.node.get_clock().now()
        t = now.nanoseconds * 1e-9
        stamp = now.to_msg()
        h.odom.publish(odometry_msg(stamp, pose, (0.0, 0.0), 'odom', 'base_link',
                                    1e-4, 1e-4, 1e-4, 1e-4))
        times = t + 0.02 * np.arange(60)
        pts = np.column_stack([pose[0] + ref_offset[0] + 0.1 * (times - t),
                               np.full(60, pose[1] + ref_offset[1])])
        h.path.publish(path_msg(stamp, 'odom', times, pts))
        h.spin(0.02)


def test_controller_drives_towards_the_reference(controller):
    h = controller
    assert h.spin_until(lambda: h.node.count_subscribers('cmd_vel') >= 1 and
                        h.peer.count_subscribers('odom') >= 1)
    _feed(h, (0.0, 0.0, 0.0))
    assert h.node.stop_reason is None
    assert h.cmds and h.cmds[-1][0] > 0.05


def test_non_finite_odometry_gives_zero_command_and_a_warning(controller):
    h = controller
    h.spin_until(lambda: h.peer.count_subscribers('odom') >= 1)
    _feed(h, (0.0, 0.0, 0.0))
    h.cmds.clear()
    _feed(h, (math.nan, 0.0, 0.0), seconds=0.3)
    assert h.node.stop_reason == 'odometry not finite'
    assert h.cmds and all(c == (0.0, 0.0) for c in h.cmds[-5:])
    assert all(math.isfinite(v) for c in h.cmds for v in c)


def test_stale_inputs_stop_the_robot(controller):
    h = controller
    h.spin_until(lambda: h.peer.count_subscribers('odom') >= 1)
    _feed(h, (0.0, 0.0, 0.0))
    h.spin(0.6)  # nothing fresh for longer than both timeouts
    assert 'stale' in h.node.stop_reason
    assert h.cmds[-1] == (0.0, 0.0)


def test_runtime_parameter_change_is_checked_and_applied(controller):
    node = controller.node
    bad = node.set_parameters([Parameter('control.limits.v_max_mps', value=-1.0)])[0]
    assert not bad.successful
    assert 'control.limits.v_max_mps' in bad.reason and '0.0' in bad.reason
    wrong = node.set_parameters([Parameter('control.controller', value='magic')])[0]
    assert not wrong.successful and 'control.controller' in wrong.reason
    ok = node.set_parameters([Parameter('control.controller', value='pure_pursuit')])[0]
    assert ok.successful
    assert node.controller.name == 'pure_pursuit'
    assert node.params.config.control.controller == 'pure_pursuit'
    ro = node.set_parameters([Parameter('rate_hz', value=10.0)])[0]
    assert not ro.successful  # read-only


def test_bad_startup_override_names_the_parameter(rclpy_context):
    from chaos_patrol.nodes.controller_node import ControllerNode
    with pytest.raises(StartupError, match='control.limits.a_max_mps2'):
        ControllerNode(context=rclpy_context, parameter_overrides=[
            Parameter('control.limits.a_max_mps2', value=1e6)])


def test_every_parameter_has_a_description(controller):
    node = controller.node
    names = node.list_parameters([], 10).names
    assert len(names) > 15
    for d in node.describe_parameters(names):
        if d.name == 'use_sim_time':
            continue
        assert d.description, d.name


@pytest.mark.parametrize('yaml_text, expect', [
    ('controller_node:\n  ros__parameters:\n    rate_hz: 5000.0\n', 'rate_hz'),
    ('controller_node:\n  ros__parameters:\n    odom_timeout_s: 1\n', 'odom_timeout_s'),
    ('controller_node:\n  ros__parameters:\n    control:\n      controller: fast\n',
     'control.controller'),
    ('reference_node:\n  ros__parameters:\n    reference:\n      margin_m: 7.0\n',
     'margin_m'),
    ('sim_base_node:\n  ros__parameters:\n    robot:\n      fault_wheel: both\n',
     'robot.fault_wheel'),
])
def test_bad_yaml_is_rejected_at_startup_with_the_name(tmp_path, yaml_text, expect):
    node = yaml_text.split(':')[0]
    f = tmp_path / 'bad.yaml'
    f.write_text(yaml_text)
    proc = subprocess.run([sys.executable, '-m', f'chaos_patrol.nodes.{node}', '--ros-args',
                           '--params-file', str(f)], env=ros_env(99), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert expect in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_sim_base_publishes_odometry_imu_and_ranges(rclpy_context):
    from sensor_msgs.msg import Imu, Range

    from chaos_patrol.nodes.sim_base_node import SimBaseNode
    from chaos_patrol.ranging import SENSOR_NAMES
    h = Harness(rclpy_context, SimBaseNode(context=rclpy_context, parameter_overrides=[
        Parameter('initial_x_m', value=9.5), Parameter('initial_y_m', value=5.0)]))
    got = {'odom': [], 'imu': [], 'truth': [], 'ir': {}}
    h.peer.create_subscription(Odometry, 'odom', got['odom'].append, 10)
    h.peer.create_subscription(Odometry, 'ground_truth', got['truth'].append, 10)
    h.peer.create_subscription(Imu, 'imu', got['imu'].append, 10)
    for name in SENSOR_NAMES:
        h.peer.create_subscription(Range, f'ir/{name}',
                                   lambda m, n=name: got['ir'].__setitem__(n, m), 10)
    try:
        assert h.spin_until(lambda: got['odom'] and got['imu'] and got['truth'] and
                            len(got['ir']) == 8, 10.0)
        odom = got['odom'][-1]
        assert (odom.header.frame_id, odom.child_frame_id) == ('odom', 'base_link')
        cov = np.array(odom.pose.covariance).reshape(6, 6)
        assert np.all(np.diag(cov) > 0.0)
        assert odom.pose.pose.position.x == pytest.approx(9.5, abs=0.05)
        imu = got['imu'][-1]
        assert imu.orientation_covariance[0] == -1.0
        front = got['ir']['front_left']
        assert front.radiation_type == Range.INFRARED
        assert (front.min_range, front.max_range) == pytest.approx((0.10, 0.80))
        assert front.range == pytest.approx(0.42, abs=0.03)  # the x = 10 m wall
        assert got['ir']['back_left'].range == float('inf')
    finally:
        h.close()


def _reference_node_at(context, pose, **overrides):
    """A reference_node that has received the robot's pose; returns (harness, paths, modes)."""
    from std_msgs.msg import Int32

    from chaos_patrol.nodes.reference_node import ReferenceNode
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    h = Harness(context, ReferenceNode(context=context, parameter_overrides=params))
    paths, modes = [], []
    h.peer.create_subscription(Path, 'reference/path', paths.append, 10)
    h.peer.create_subscription(Int32, 'reference/mode', modes.append, 10)
    odom = h.peer.create_publisher(Odometry, 'odom', 10)

    def fed():
        odom.publish(odometry_msg(h.node.get_clock().now().to_msg(), pose, (0.0, 0.0), 'odom',
                                  'base_link', 1e-4, 1e-4, 1e-4, 1e-4))
        return len(paths) >= 3 and modes
    assert h.spin_until(fed, 15.0)
    return h, paths, modes


def test_reference_node_publishes_a_stamped_preview_and_the_mode(rclpy_context):
    from chaos_patrol.nodes.common import path_arrays, stamp_to_s
    from chaos_patrol.nodes.reference_node import MAX_PREVIEW_S
    h, paths, modes = _reference_node_at(rclpy_context, (3.0, 7.0, 0.5))
    try:
        msg = paths[-1]
        times, pts = path_arrays(msg)
        now = stamp_to_s(msg.header.stamp)
        assert times[0] == pytest.approx(now, abs=1e-3)
        assert np.all(np.diff(times) > 0)
        assert times[-1] - now == pytest.approx(1.0, abs=0.05)
        assert times[-1] - now <= MAX_PREVIEW_S
        assert np.all((pts >= 1.0 - 1e-9) & (pts <= 9.0 + 1e-9))
        assert 0 <= modes[-1].data < 2
        # the path leaves from where the robot stands, at most at the speed cap
        first, _ = path_arrays(paths[0])
        assert np.hypot(*(path_arrays(paths[0])[1][0] - (3.0, 7.0))) < 0.25 * 0.1 + 1e-6
        bad = h.node.set_parameters([Parameter('preview_horizon_s', value=10.0)])[0]
        assert not bad.successful and 'preview_horizon_s' in bad.reason
    finally:
        h.close()


def _path_points(buffer):
    """The node's path at 5, 10, ..., 120 s after its start."""
    return np.array([buffer.window(t, 0.0, 0.02)[1][0] for t in np.arange(5.0, 120.1, 5.0)])


def test_a_restarted_reference_node_continues_from_the_robot_with_a_new_path(rclpy_context):
    """Found 2: two starts with one key gave the same path (0.0 m apart over 120 s), and a
    restart snapped the reference back to the dock."""
    from chaos_patrol.nodes.common import path_arrays
    paths_of_starts = []
    for pose in [(1.0, 1.0, 0.0), (6.5, 2.5, 1.0)]:
        h, paths, _ = _reference_node_at(rclpy_context, pose)
        try:
            assert np.hypot(*(path_arrays(paths[0])[1][0] - pose[:2])) < 0.05
            paths_of_starts.append(_path_points(h.node.buffer))
        finally:
            h.close()
    # the same key and the same start point: still a different path
    h, _, _ = _reference_node_at(rclpy_context, (6.5, 2.5, 1.0))
    try:
        again = _path_points(h.node.buffer)
    finally:
        h.close()
    assert np.max(np.hypot(*(again - paths_of_starts[1]).T)) > 2.0
