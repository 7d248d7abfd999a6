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


def _feed(h, pose, ref_offset=(0.5, 0.0), seconds=0.6, frame='odom', ref_origin=None):
    """Publish odometry at pose and a moving reference ahead of it for ``seconds``."""
    origin = pose[:2] if ref_origin is None else ref_origin
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = h.node.get_clock().now()
        t = now.nanoseconds * 1e-9
        stamp = now.to_msg()
        h.odom.publish(odometry_msg(stamp, pose, (0.0, 0.0), 'odom', 'base_link',
                                    1e-4, 1e-4, 1e-4, 1e-4))
        times = t + 0.02 * np.arange(60)
        pts = np.column_stack([origin[0] + ref_offset[0] + 0.1 * (times - t),
                               np.full(60, origin[1] + ref_offset[1])])
        h.path.publish(path_msg(stamp, frame, times, pts))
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
    # keep the odometry non-finite until five commands went out after it (commands in flight
    # when it turned NaN may still arrive first on a loaded machine)
    end = time.monotonic() + 10.0
    while time.monotonic() < end and not (
            len(h.cmds) >= 5 and all(c == (0.0, 0.0) for c in h.cmds[-5:])):
        _feed(h, (math.nan, 0.0, 0.0), seconds=0.1)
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


def test_an_outage_gives_one_warning_and_one_reset_not_one_per_step(controller):
    """Found 5: a 1 s outage gave 39 warnings and 39 controller resets (the reason carried the
    data's age)."""
    h = controller
    h.spin_until(lambda: h.peer.count_subscribers('odom') >= 1)
    _feed(h, (0.0, 0.0, 0.0))
    resets = []
    original = h.node.controller.reset
    h.node.controller.reset = lambda: (resets.append(1), original())[1]
    stops = h.node.stops
    h.spin(1.0)                        # a 1 s outage of both inputs
    _feed(h, (0.0, 0.0, 0.0), seconds=0.3)
    assert h.node.stop_reason is None
    assert h.node.stops - stops == 1
    assert len(resets) == 1


def test_a_limits_change_keeps_what_the_controller_learned(controller):
    """Found 5: any accepted runtime change rebuilt the controller and dropped what t3fpc
    had learned."""
    node = controller.node
    learner = node.controller
    assert learner.name == 't3fpc'
    ok = node.set_parameters([Parameter('control.limits.v_max_mps', value=0.25),
                              Parameter('odom_timeout_s', value=0.3)])
    assert all(r.successful for r in ok)
    assert node.controller is learner and node.rebuilds == 0
    assert node.safe.limits.v_max_mps == 0.25 and learner.limits.v_max_mps == 0.25
    ok = node.set_parameters([Parameter('control.fpc.population', value=12)])[0]
    assert ok.successful, ok.reason
    assert node.controller is not learner and node.rebuilds == 1


def test_a_best_effort_odometry_source_connects(controller):
    """Found 9: reliable depth-1 subscriptions never matched a best-effort odometry."""
    from rclpy.qos import qos_profile_sensor_data
    h = controller
    h.odom = h.peer.create_publisher(Odometry, 'odom', qos_profile_sensor_data)
    assert h.spin_until(lambda: h.odom.get_subscription_count() >= 1)
    _feed(h, (0.0, 0.0, 0.0))
    assert h.node.stop_reason is None and h.cmds[-1][0] > 0.05


def test_the_controller_checks_the_frames(controller):
    """Found 7: the controller never checked that the reference and odometry frames agree."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    h = controller
    h.spin_until(lambda: h.peer.count_subscribers('odom') >= 1)
    _feed(h, (0.0, 0.0, 0.0), frame='map')          # the path in map, no localisation yet
    assert 'localisation' in h.node.stop_reason and h.cmds[-1] == (0.0, 0.0)
    _feed(h, (0.0, 0.0, 0.0), frame='elsewhere')
    assert "'elsewhere'" in h.node.stop_reason and h.cmds[-1] == (0.0, 0.0)
    loc = h.peer.create_publisher(PoseWithCovarianceStamped, 'pose', 10)
    h.spin_until(lambda: loc.get_subscription_count() >= 1)
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = 'map'
    msg.header.stamp = h.node.get_clock().now().to_msg()
    msg.pose.pose.position.x = 3.0                   # map -> odom is a 3 m shift in x
    msg.pose.pose.orientation.w = 1.0
    loc.publish(msg)
    h.spin(0.1)
    _feed(h, (0.0, 0.0, 0.0), frame='map', ref_origin=(3.0, 0.0))
    assert h.node.stop_reason is None and h.cmds[-1][0] > 0.05
    pose, _ = h.node.robot.in_frame('map')
    np.testing.assert_allclose(pose, (3.0, 0.0, 0.0), atol=1e-9)


def test_a_robot_that_does_not_move_is_reported_blocked_not_tracking(controller):
    """Found 4: the robot stood stopped by the IR guard 4.8 m off the reference while the
    controller reported "tracking"."""
    from diagnostic_msgs.msg import DiagnosticArray
    h = controller
    diags = []
    h.peer.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.extend(
        s.message for s in m.status if s.name.endswith('controller_node')), 10)
    h.spin_until(lambda: h.peer.count_subscribers('odom') >= 1)
    _feed(h, (1.0, 1.0, 0.0), seconds=3.5)           # commanded forward, never moves
    h.node.on_diagnostics()
    h.spin(0.1)
    assert diags and diags[-1].startswith('blocked'), diags


def test_the_diagnostics_say_which_horizon_prediction_runs(controller):
    """numba is optional: the compiled kernels or the numpy path, and the log says why."""
    from diagnostic_msgs.msg import DiagnosticArray
    h = controller
    values = []
    h.peer.create_subscription(DiagnosticArray, '/diagnostics', lambda m: values.extend(
        {kv.key: kv.value for kv in s.values} for s in m.status
        if s.name.endswith('controller_node')), 10)
    h.spin_until(lambda: h.peer.count_subscribers('odom') >= 1)
    h.node.on_diagnostics()
    h.spin(0.1)
    backend = h.node.controller.horizon.backend
    assert backend in ('numba', 'numpy')
    assert values and values[-1]['horizon_prediction'] == backend, values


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
        assert odom.pose.pose.position.x == 0.0           # odom starts where the robot does
        truth = got['truth'][-1]
        assert truth.header.frame_id == 'map'
        assert truth.pose.pose.position.x == pytest.approx(9.5, abs=1e-6)
        imu = got['imu'][-1]
        assert imu.orientation_covariance[0] == -1.0
        front = got['ir']['front_left']
        assert front.radiation_type == Range.INFRARED
        assert (front.min_range, front.max_range) == pytest.approx((0.10, 0.80))
        assert front.range == pytest.approx(0.42, abs=0.03)  # the x = 10 m wall
        assert got['ir']['back_left'].range == float('inf')
    finally:
        h.close()


def test_sim_odometry_drifts_continuously_and_the_localised_pose_is_in_map(rclpy_context):
    """Found 7: the simulated odom carried white noise (REP 105 wants it continuous), the
    patrol area lived in the drifting odom, and two robots' frames collided on /tf."""
    from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped

    from chaos_patrol.frames import compose
    from chaos_patrol.nodes.common import pose_from_odometry, quaternion_to_yaw
    from chaos_patrol.nodes.sim_base_node import SimBaseNode
    h = Harness(rclpy_context, SimBaseNode(context=rclpy_context, parameter_overrides=[
        Parameter('initial_x_m', value=2.0), Parameter('initial_y_m', value=3.0),
        Parameter('frame_prefix', value='robot7/'), Parameter('guard.enabled', value=False)]))
    odom, truth, located = [], [], []
    h.peer.create_subscription(Odometry, 'odom', odom.append, 100)
    h.peer.create_subscription(Odometry, 'ground_truth', truth.append, 100)
    h.peer.create_subscription(PoseWithCovarianceStamped, 'pose', located.append, 100)
    cmd = h.peer.create_publisher(TwistStamped, 'cmd_vel', 10)
    try:
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            m = TwistStamped()
            m.header.stamp = h.node.get_clock().now().to_msg()
            m.twist.linear.x, m.twist.angular.z = 0.3, 0.4
            cmd.publish(m)
            h.spin(0.02)
        assert len(odom) > 100 and len(located) > 20
        frames = (odom[-1].header.frame_id, odom[-1].child_frame_id)
        assert frames == ('robot7/odom', 'robot7/base_link')
        assert located[-1].header.frame_id == 'map'
        xy = np.array([pose_from_odometry(m)[0][:2] for m in odom])
        step = np.hypot(*np.diff(xy, axis=0).T)
        assert step.max() < 0.3 * 0.05                    # continuous: no jumps
        start = np.array([2.0, 3.0, 0.0])
        odom_in_map = compose(start, pose_from_odometry(odom[-1])[0])
        true = pose_from_odometry(truth[-1])[0]
        drift = np.hypot(*(odom_in_map[:2] - true[:2]))
        assert 1e-4 < drift < 0.1                        # it drifts, slowly
        p = located[-1].pose.pose
        loc = np.array([p.position.x, p.position.y, quaternion_to_yaw(p.orientation)])
        assert np.hypot(*(loc[:2] - true[:2])) < 0.1     # within the sampling lag + noise
    finally:
        h.close()


def _reference_node_at(context, pose, **overrides):
    """A reference_node that has received the robot's pose; returns (harness, paths, modes)."""
    from std_msgs.msg import Int32

    from chaos_patrol.nodes.reference_node import ReferenceNode
    overrides.setdefault('frame_id', 'odom')       # no localisation in these tests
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
    # one nonce gave exactly the same path (0.0 m); fresh nonces part by metres (1.3 m was the
    # least seen over 120 s), so 0.5 m tells a new path from the same one without chance
    assert np.max(np.hypot(*(again - paths_of_starts[1]).T)) > 0.5


def test_reference_lifecycle_and_operator_start_pause_stop(rclpy_context):
    """Found 8: the path's clock started with the process; there was no start, pause or stop,
    and no patrol state on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    from chaos_patrol.nodes.common import lifecycle_state, path_arrays
    h, paths, _ = _reference_node_at(rclpy_context, (2.0, 2.0, 0.0))
    diags = []
    h.peer.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.extend(
        (s.message, {kv.key: kv.value for kv in s.values}) for s in m.status), 10)

    def call(name):
        client = h.peer.create_client(Trigger, f'patrol/{name}')
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(Trigger.Request())
        assert h.spin_until(future.done, 5.0)
        return future.result()
    try:
        assert lifecycle_state(h.node) == 'active'
        assert h.node.patrol.state == 'patrolling'
        assert call('pause').success
        h.spin(0.3)
        n = len(paths)
        h.spin(0.5)
        held = np.array([path_arrays(m)[1] for m in paths[n:]]).reshape(-1, 2)
        assert len(held) and np.ptp(held, axis=0).max() == 0.0      # holding one point
        assert diags[-1][1]['patrol_state'] == 'paused'
        assert not call('pause').success                            # not twice
        assert call('resume').success
        assert call('stop').success
        h.spin(0.3)
        n = len(paths)
        h.spin(0.5)
        assert len(paths) == n                                      # no reference when stopped
        assert 'stopped' in diags[-1][0]
        h.node.trigger_deactivate()
        assert lifecycle_state(h.node) == 'inactive'
        assert not call('start').success                            # only while active
        h.node.trigger_activate()                                   # t = 0 again, from the pose
        assert h.node.patrol.state == 'patrolling'
    finally:
        h.close()


def test_markers_show_the_preview_the_patrol_area_and_the_obstacles(rclpy_context):
    from visualization_msgs.msg import Marker, MarkerArray

    from chaos_patrol.nodes.common import path_arrays
    from chaos_patrol.nodes.sim_base_node import SimBaseNode
    h, paths, _ = _reference_node_at(rclpy_context, (2.0, 2.0, 0.0))
    got = []
    h.peer.create_subscription(MarkerArray, 'reference/markers', got.append, 10)
    try:
        assert h.spin_until(lambda: any(len(m.markers) == 3 for m in got), 5.0)
        by_ns = {(m.ns, m.id): m for m in got[-1].markers}
        area = by_ns['patrol_area', 0]
        assert area.type == Marker.LINE_STRIP and area.header.frame_id == 'odom'
        xs = [p.x for p in area.points]
        assert (min(xs), max(xs)) == (0.0, 10.0)
        preview = np.array([(p.x, p.y) for p in by_ns['reference_preview', 0].points])
        assert np.hypot(*(preview[0] - path_arrays(paths[-1])[1][0])) < 0.2
    finally:
        h.close()
    sim = Harness(rclpy_context, SimBaseNode(context=rclpy_context, parameter_overrides=[
        Parameter('ranging.circle_obstacles', value=[6.0, 4.0, 0.3])]))
    obstacles = []
    sim.peer.create_subscription(MarkerArray, 'obstacles/markers', obstacles.append, 10)
    try:
        assert sim.spin_until(lambda: obstacles, 5.0)
        m = obstacles[-1].markers[0]
        assert (m.type, m.header.frame_id) == (Marker.CYLINDER, 'map')
        assert (m.pose.position.x, m.pose.position.y, m.scale.x) == (6.0, 4.0, 0.6)
    finally:
        sim.close()
