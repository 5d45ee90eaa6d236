"""
One bearing: bearing_monitor in its namespace with a params file (Python frontend).

    ros2 launch acbb_ros monitor.launch.py namespace:=/spindle/front rig:=true

The same arguments and nodes as monitor.launch.xml.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node, PushRosNamespace

PACKAGE = 'acbb_ros'


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    arguments = [
        DeclareLaunchArgument(
            'namespace', default_value='/spindle/front', description="this bearing's namespace"
        ),
        DeclareLaunchArgument(
            'params_file',
            default_value=os.path.join(share, 'config', 'monitor.yaml'),
            description='bearing_monitor parameters (top key /** or bearing_monitor)',
        ),
        DeclareLaunchArgument(
            'rig', default_value='false', description='also start the simulated rig bearing_rig'
        ),
        DeclareLaunchArgument(
            'rig_params_file',
            default_value=os.path.join(share, 'config', 'rig.yaml'),
            description='bearing_rig parameters',
        ),
        DeclareLaunchArgument(
            'use_sim_time', default_value='false', description='follow /clock (bag replay)'
        ),
        DeclareLaunchArgument(
            'managed',
            default_value='false',
            description='start bearing_monitor_managed instead',
        ),
    ]
    params = [
        LaunchConfiguration('params_file'),
        {'use_sim_time': LaunchConfiguration('use_sim_time')},
    ]
    managed = LaunchConfiguration('managed')
    nodes = GroupAction(
        [
            PushRosNamespace(LaunchConfiguration('namespace')),
            Node(
                package=PACKAGE,
                executable='bearing_monitor',
                name='bearing_monitor',
                output='screen',
                parameters=params,
                condition=UnlessCondition(managed),
            ),
            Node(
                package=PACKAGE,
                executable='bearing_monitor_managed',
                name='bearing_monitor',
                output='screen',
                parameters=params,
                condition=IfCondition(managed),
            ),
            Node(
                package=PACKAGE,
                executable='bearing_rig',
                name='bearing_rig',
                output='screen',
                parameters=[
                    LaunchConfiguration('rig_params_file'),
                    {'use_sim_time': LaunchConfiguration('use_sim_time')},
                ],
                condition=IfCondition(LaunchConfiguration('rig')),
            ),
        ]
    )
    return LaunchDescription([*arguments, nodes])
