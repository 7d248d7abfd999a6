"""The real robot: reference_node, controller_node, serial_bridge_node (config/robot.yaml)
and robot_state_publisher with the robot's URDF (base_link -> ir_* and imu_link).

    ros2 launch chaos_patrol robot.launch.py [port:=/dev/serial/by-id/...] [namespace:=robot1]
        [frame_prefix:=robot1/] [params:=/path/to/robot.yaml]

The patrol area is in ``map``: run a localisation that publishes the robot's pose in map on
``pose`` (remap AMCL's ``amcl_pose``), or set ``frame_id: odom`` for reference_node in the
parameter file to patrol in the odometry frame.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory('chaos_patrol')
    default_params = os.path.join(share, 'config', 'robot.yaml')
    with open(os.path.join(share, 'urdf', 'chaos_patrol.urdf')) as f:
        urdf = f.read()
    params = LaunchConfiguration('params')
    prefix = {'frame_prefix': LaunchConfiguration('frame_prefix')}
    common = dict(package='chaos_patrol', namespace=LaunchConfiguration('namespace'),
                  output='screen')
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=default_params,
                              description='parameter file for all nodes'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph'),
        DeclareLaunchArgument('frame_prefix', default_value='',
                              description='prefix of this robot\'s frames, e.g. robot1/'),
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB0',
                              description='serial port of the base MCU'),
        Node(executable='reference_node', name='reference_node',
             parameters=[params, prefix], **common),
        Node(executable='controller_node', name='controller_node',
             parameters=[params, prefix], **common),
        Node(executable='serial_bridge_node', name='serial_bridge_node',
             parameters=[params, {'port': LaunchConfiguration('port')}, prefix], **common),
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             name='robot_state_publisher', namespace=LaunchConfiguration('namespace'),
             parameters=[{'robot_description': urdf,
                          'frame_prefix': LaunchConfiguration('frame_prefix')}],
             output='screen'),
    ])
