"""The nodes on a map: the map topic (transient local), and "blocked" / "re-planned"."""

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from chaos_patrol.maps import load_map
from chaos_patrol.nodes.common import odometry_msg, path_arrays
from chaos_patrol.planning import PlanningGrid

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning')


def spin_until(executor, predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        executor.spin_once(timeout_sec=0.01)
    return predicate()


def mapped(**extra):
    values = {'reference.guidance': 'mapped', 'reference.map.robot_radius_m': 0.15,
              'reference.map.clearance_m': 0.1, **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


def test_reference_node_patrols_the_map_it_receives_on_the_map_topic(rclpy_context):
    import rclpy

    from chaos_patrol.nodes.reference_node import ReferenceNode
    from chaos_patrol.nodes.sim_base_node import SimBaseNode
    ex = SingleThreadedExecutor(context=rclpy_context)
    # the map is published before the reference node exists: only a latched topic delivers it
    sim = SimBaseNode(context=rclpy_context, parameter_overrides=[
        Parameter('publish_map', value=True), Parameter('ranging.map_yaml', value='office'),
        Parameter('initial_x_m', value=1.0), Parameter('initial_y_m', value=10.0)])
    ex.add_node(sim)
    ex.spin_once(timeout_sec=0.05)
    ref = ReferenceNode(context=rclpy_context, parameter_overrides=mapped(**{
        'reference.map.use_map_topic': True}))
    peer = rclpy.create_node('peer', context=rclpy_context)
    paths = []
    peer.create_subscription(Path, 'reference/path', paths.append, 10)
    for node in (ref, peer):
        ex.add_node(node)
    try:
        assert spin_until(ex, lambda: len(paths) >= 3, 20.0), 'no path from the map topic'
        assert ref.grid is not None and ref.grid.name == 'map topic'
        office = load_map('office')
        np.testing.assert_array_equal(ref.grid.occupied, office.occupied)
        _, pts = path_arrays(paths[-1])
        assert np.hypot(*(pts[0] - (1.0, 10.0))) < 0.1        # from the robot's pose
        gen = ref.buffer.generator
        _, ahead = ref.buffer.window(0.0, 60.0, 0.1)
        pg = PlanningGrid(office, 0.25, 0.1)
        assert pg.clearance_at(ahead).min() >= 0.25 - 1e-6      # in the office's free space
        assert gen.guidance.planner is ref.prepared
    finally:
        ex.shutdown()
        for node in (sim, ref, peer):
            node.destroy_node()


def test_diagnostics_say_blocked_then_replanned_for_a_robot_that_does_not_move(rclpy_context):
    import rclpy

    from chaos_patrol.nodes.reference_node import ReferenceNode
    ex = SingleThreadedExecutor(context=rclpy_context)
    ref = ReferenceNode(context=rclpy_context, parameter_overrides=mapped(**{
        'frame_id': 'odom',   # no localisation here: the fake robot's odometry is the pose
        'reference.map.yaml_file': 'room', 'reference.mapped.progress_timeout_s': 1.0,
        'reference.mapped.hold_s': 1.0, 'reference.mapped.lag_m': 0.2}))
    peer = rclpy.create_node('peer', context=rclpy_context)
    messages = []

    def on_diag(msg):
        messages.extend(s.message for s in msg.status if 'reference_node' in s.name)
    peer.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    odom = peer.create_publisher(Odometry, 'odom', 10)
    for node in (ref, peer):
        ex.add_node(node)

    def stuck():
        odom.publish(odometry_msg(ref.get_clock().now().to_msg(), (1.0, 1.0, 0.0), (0.0, 0.0),
                                  'odom', 'base_link', 1e-4, 1e-4, 1e-4, 1e-4))
        return any(m.startswith('re-planned') for m in messages)
    try:
        assert spin_until(ex, stuck, 20.0), messages
        blocked = [i for i, m in enumerate(messages) if m.startswith('blocked')]
        replanned = [i for i, m in enumerate(messages) if m.startswith('re-planned')]
        assert blocked and blocked[0] < replanned[0]
        assert not any('tracking' in m for m in messages)
        assert ref.buffer.generator.guidance.status()['replans'] >= 1
    finally:
        ex.shutdown()
        for node in (ref, peer):
            node.destroy_node()
