"""The real robot: reference_node, controller_node, serial_bridge_node (config/robot.yaml)
and robot_state_publisher with the robot's URDF (base_link -> ir_* and imu_link).

    ros2 launch chaos_patrol robot.launch.py [params:=/path/to/robot.yaml] [namespace:=robot1]
        [port:=/dev/serial/by-id/...] [key_file:=...] [link_key_file:=...] [frame_prefix:=robot1/]

The parameter file carries the robot's settings; ``port``, ``key_file``, ``link_key_file`` and
``frame_prefix`` given here override it, and left empty (the default) they keep the file's
value. The robot refuses the public demo keys whatever the parameter file says
(``allow_demo_keys:=true`` for a bench test only): make the robot's keys first (README "Keys
and the secure path").

The patrol area is in ``map``: run a localisation that publishes the robot's pose in map on
``pose`` (remap AMCL's ``amcl_pose``), or set ``frame_id: odom`` for reference_node in the
parameter file to patrol in the odometry frame.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

#: launch argument -> the nodes it overrides (only when given: empty keeps the file's value)
OVERRIDES = {'port': ('serial_bridge_node',), 'key_file': ('reference_node',),
             'link_key_file': ('serial_bridge_node',),
             'frame_prefix': ('reference_node', 'controller_node', 'serial_bridge_node',
                              'robot_state_publisher')}


def nodes(context):
    """The nodes, with the launch arguments that were given as parameter overrides."""
    args = context.launch_configurations
    share = get_package_share_directory('chaos_patrol')
    with open(os.path.join(share, 'urdf', 'chaos_patrol.urdf')) as f:
        urdf = f.read()

    def given(node):
        out = {k: args[k] for k, who in OVERRIDES.items() if node in who and args.get(k)}
        if node in ('reference_node', 'serial_bridge_node'):   # always: not the file's say
            out['allow_demo_keys'] = args['allow_demo_keys'].strip().lower() == 'true'
        return out

    out = [Node(package='chaos_patrol', executable=name, name=name,
                namespace=args['namespace'], parameters=[args['params'], given(name)],
                output='screen')
           for name in ('reference_node', 'controller_node', 'serial_bridge_node')]
    out.append(Node(package='robot_state_publisher', executable='robot_state_publisher',
                    name='robot_state_publisher', namespace=args['namespace'],
                    parameters=[args['params'],   # its /** block: frame_prefix
                                {'robot_description': urdf, **given('robot_state_publisher')}],
                    output='screen'))
    return out


def generate_launch_description():
    share = get_package_share_directory('chaos_patrol')
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=os.path.join(share, 'config', 'robot.yaml'),
                              description='parameter file for all nodes'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph'),
        DeclareLaunchArgument('port', default_value='',
                              description='serial port of the base MCU (empty: the file\'s)'),
        DeclareLaunchArgument('key_file', default_value='',
                              description='the patrol key (chaos_patrol_keygen; empty: the '
                                          'file\'s)'),
        DeclareLaunchArgument('link_key_file', default_value='',
                              description='the robot\'s link key (chaos_patrol_keygen --link; '
                                          'empty: the file\'s)'),
        DeclareLaunchArgument('frame_prefix', default_value='',
                              description='prefix of this robot\'s frames, e.g. robot1/ '
                                          '(empty: the file\'s)'),
        DeclareLaunchArgument('allow_demo_keys', default_value='false',
                              description='true: accept the PUBLIC demo keys (a bench test '
                                          'without keys; never on a patrol)'),
        OpaqueFunction(function=nodes),
    ])
