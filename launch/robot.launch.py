"""The real robot: reference_node, controller_node and serial_bridge_node (config/robot.yaml).

    ros2 launch chaos_patrol robot.launch.py [port:=/dev/serial/by-id/...] [namespace:=robot1]
        [link_key_file:=robot1.link.key]
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('chaos_patrol'), 'config',
                                  'robot.yaml')
    params = LaunchConfiguration('params')
    namespace = LaunchConfiguration('namespace')
    common = dict(package='chaos_patrol', namespace=namespace, output='screen')
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=default_params,
                              description='parameter file for all nodes'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph'),
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB0',
                              description='serial port of the base MCU'),
        DeclareLaunchArgument('link_key_file', default_value='',
                              description='the robot\'s link key (chaos_patrol_keygen --link); '
                                          'empty: the PUBLIC demo key'),
        Node(executable='reference_node', name='reference_node', parameters=[params],
             **common),
        Node(executable='controller_node', name='controller_node', parameters=[params],
             **common),
        Node(executable='serial_bridge_node', name='serial_bridge_node',
             parameters=[params, {'port': LaunchConfiguration('port'),
                                  'link_key_file': LaunchConfiguration('link_key_file')}],
             **common),
    ])
