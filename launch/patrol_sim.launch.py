"""Simulated patrol: reference_node, controller_node and sim_base_node with config/sim.yaml,
and robot_state_publisher with the robot's URDF.

    ros2 launch chaos_patrol patrol_sim.launch.py [namespace:=robot1] [frame_prefix:=robot1/]
        [params:=/path/to.yaml]

Without the ros2 CLI use ``patrol_sim`` (same graph, plus a recorded report).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory('chaos_patrol')
    default_params = os.path.join(share, 'config', 'sim.yaml')
    with open(os.path.join(share, 'urdf', 'chaos_patrol.urdf')) as f:
        urdf = f.read()
    params = LaunchConfiguration('params')
    namespace = LaunchConfiguration('namespace')
    prefix = {'frame_prefix': LaunchConfiguration('frame_prefix')}
    nodes = [Node(package='chaos_patrol', executable=name, name=name, namespace=namespace,
                  parameters=[params, prefix], output='screen')
             for name in ('reference_node', 'controller_node', 'sim_base_node')]
    return LaunchDescription([
        DeclareLaunchArgument('params', default_value=default_params,
                              description='parameter file for all nodes'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole graph'),
        DeclareLaunchArgument('frame_prefix', default_value='',
                              description='prefix of this robot\'s frames, e.g. robot1/'),
        *nodes,
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             name='robot_state_publisher', namespace=namespace,
             parameters=[{'robot_description': urdf,
                          'frame_prefix': LaunchConfiguration('frame_prefix')}],
             output='screen'),
    ])
