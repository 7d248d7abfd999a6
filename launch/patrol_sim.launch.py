"""Simulated patrol: reference_node, controller_node and sim_base_node with config/sim.yaml,
and robot_state_publisher with the robot's URDF.

    ros2 launch chaos_patrol patrol_sim.launch.py [namespace:=robot1] [frame_prefix:=robot1/]
        [params:=/path/to.yaml] [key_file:=...]

``key_file`` and ``frame_prefix`` given here override the parameter file; left empty (the
default) they keep the file's value. Without the ros2 CLI use ``patrol_sim`` (same graph,
plus a recorded report).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

#: launch argument -> the nodes it overrides (only when given: empty keeps the file's value)
OVERRIDES = {'key_file': ('reference_node',),
             'frame_prefix': ('reference_node', 'controller_node', 'sim_base_node',
                              'robot_state_publisher')}


def nodes(context):
    """The nodes, with the launch arguments that were given as parameter overrides."""
    args = context.launch_configurations
    share = get_package_share_directory('chaos_patrol')
    with open(os.path.join(share, 'urdf', 'chaos_patrol.urdf')) as f:
        urdf = f.read()

    def given(node):
        return {k: args[k] for k, who in OVERRIDES.items() if node in who and args.get(k)}

    out = [Node(package='chaos_patrol', executable=name, name=name,
                namespace=args['namespace'], parameters=[args['params'], given(name)],
                output='screen')
           for name in ('reference_node', 'controller_node', 'sim_base_node')]
    out.append(Node(package='robot_state_publisher', executable='robot_state_publisher',
                    name='robot_state_publisher', namespace=args['namespace'],
                    parameters=[args['params'],   # its /** block: frame_prefix
                                {'robot_description': urdf, **given('robot_state_publisher')}],
                    output='screen'))
    return out


def generate_launch_description():
    share = get_package_share_directory('chaos_patrol')
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=os.path.join(share, 'config', 'sim.yaml'),
                              description='parameter file for all nodes'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph'),
        DeclareLaunchArgument('key_file', default_value='',
                              description='the patrol key (chaos_patrol_keygen; empty: the '
                                          'file\'s)'),
        DeclareLaunchArgument('frame_prefix', default_value='',
                              description='prefix of this robot\'s frames, e.g. robot1/ '
                                          '(empty: the file\'s)'),
        OpaqueFunction(function=nodes),
    ])
