"""Simulated patrol: reference_node, controller_node and sim_base_node with config/sim.yaml.

    ros2 launch chaos_patrol patrol_sim.launch.py [namespace:=robot1] [params:=/path/to.yaml]

Without the ros2 CLI use ``patrol_sim`` (same graph, plus a recorded report).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('chaos_patrol'), 'config',
                                  'sim.yaml')
    params = LaunchConfiguration('params')
    namespace = LaunchConfiguration('namespace')
    nodes = [Node(package='chaos_patrol', executable=name, name=name, namespace=namespace,
                  parameters=[params], output='screen')
             for name in ('reference_node', 'controller_node', 'sim_base_node')]
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=default_params,
                              description='parameter file for all nodes'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph'),
        *nodes,
    ])
