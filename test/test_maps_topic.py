"""reference_node on a map it only gets on the ``map`` topic, and a map that changes under it.

The maps are drawn here at random (rooms, a dividing wall with a door, boxes), so the node
cannot have them from a file.
"""

import math
import time

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Range

from chaos_patrol.maps import OccupancyMap
from chaos_patrol.nodes.common import occupancy_grid_msg, odometry_msg
from chaos_patrol.planning import PlanningGrid
from random_maps import INFLATION, RES, along, random_rooms

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning')


def spin_until(executor, predicate, timeout, tick=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        if tick is not None:
            tick()
        executor.spin_once(timeout_sec=0.01)
    return predicate()


def test_reference_node_patrols_a_map_it_did_not_draw_and_replans_at_once_on_a_new_one(
        rclpy_context):
    import rclpy

    from chaos_patrol.nodes.reference_node import ReferenceNode
    rng = np.random.default_rng(2026)
    first, dock = random_rooms(rng)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ref = ReferenceNode(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {
            'frame_id': 'odom',   # no localisation here: the fake robot's odometry is the pose
            'reference.guidance': 'mapped', 'reference.map.use_map_topic': True,
            'reference.map.robot_radius_m': 0.15, 'reference.map.clearance_m': 0.1}.items()])
    peer = rclpy.create_node('peer', context=rclpy_context)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    pub_map = peer.create_publisher(OccupancyGrid, 'map', latched)
    odom = peer.create_publisher(Odometry, 'odom', 10)
    front = peer.create_publisher(Range, 'ir/front_left', 10)
    for node in (ref, peer):
        ex.add_node(node)

    def robot():
        odom.publish(odometry_msg(ref.get_clock().now().to_msg(), (dock[0], dock[1], 0.0),
                                  (0.0, 0.0), 'odom', 'base_link', 1e-4, 1e-4, 1e-4, 1e-4))
    try:
        pub_map.publish(occupancy_grid_msg(peer.get_clock().now().to_msg(), 'odom', first))
        assert spin_until(ex, lambda: ref.buffer is not None, 20.0, robot), 'no path'
        assert ref.grid.name == 'map topic'
        np.testing.assert_array_equal(ref.grid.occupied, first.occupied)
        guidance = ref.buffer.generator.guidance
        pg1 = PlanningGrid(first, INFLATION, 0.1)
        _, pts = ref.buffer.window(0.0, 2.0, 0.05)
        assert np.hypot(*(pts[0] - dock)) < 0.1                 # from the robot's pose
        assert pg1.clearance_at(pts).min() >= INFLATION - 1e-6   # in that map's free space

        # a box over the route 1.5 m ahead: the new map must take effect at once
        route = np.array(guidance.route)
        spot = along(route, 1.5)
        second_occ = first.occupied.copy()
        r, c, _ = first.cell_of(spot)
        second_occ[max(r - 8, 0):r + 8, max(c - 8, 0):c + 8] = True
        second = OccupancyMap(second_occ, RES, first.origin, name='random rooms 2')
        pg2 = PlanningGrid(second, INFLATION, 0.1)
        crossing = np.vstack([np.linspace(a, b, 50) for a, b in zip(route[:-1], route[1:])])
        assert pg2.clearance_at(crossing).min() < INFLATION      # the old route ran into it
        # the points the buffer handed out before the map came stay as they were (up to its
        # 2 s preview): the guarantee starts where the generator stood when the map was set
        handed_out = []
        set_map = guidance.set_map

        def recording_set_map(*args, **kwargs):
            handed_out.append(ref.buffer._t[-1])
            return set_map(*args, **kwargs)
        guidance.set_map = recording_set_map
        pub_map.publish(occupancy_grid_msg(peer.get_clock().now().to_msg(), 'odom', second))
        assert spin_until(ex, lambda: np.array_equal(ref.grid.occupied, second.occupied),
                          20.0, robot), 'the second map was not taken'
        assert ref.buffer.generator.guidance is guidance        # the same path goes on
        assert len(handed_out) == 1
        _, after = ref.buffer.window(handed_out[0], 60.0, 0.05)
        assert pg2.clearance_at(after).min() >= INFLATION - 1e-6
        assert guidance.status()['diversions'] >= 1

        # an IR hit the map does not explain blocks cells round it for a while
        hits = guidance.status()['ir_hits']
        msg = Range()
        msg.header.frame_id = 'front_left'
        msg.range = 0.3

        def seen():
            front.publish(msg)
            robot()
            return guidance.status()['ir_hits'] > hits
        assert spin_until(ex, seen, 10.0)
        point = dock + (0.08 + 0.3, 0.04)
        assert guidance.layer.blocked_at(point, guidance.t)
        # and a reading that sees through it clears it: +inf up to the message's max_range
        # (REP 117); ir_clearing is on in the shipped design
        msg.range, msg.max_range = math.inf, 0.8

        def cleared():
            front.publish(msg)
            robot()
            return not guidance.layer.blocked_at(point, guidance.t)
        assert spin_until(ex, cleared, 10.0)
        assert guidance.status()['ir_cleared'] >= 1

        # refused: a map in another frame, and one whose data does not fit its size
        wrong_frame = occupancy_grid_msg(peer.get_clock().now().to_msg(), 'map', first)
        ref.on_map(wrong_frame)
        bad_size = occupancy_grid_msg(peer.get_clock().now().to_msg(), 'odom', first)
        bad_size.info.width += 1
        ref.on_map(bad_size)
        np.testing.assert_array_equal(ref.grid.occupied, second.occupied)
    finally:
        ex.shutdown()
        for node in (ref, peer):
            node.destroy_node()
