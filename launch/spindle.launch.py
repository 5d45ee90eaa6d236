"""
A spindle with two bearings, one bearing_monitor each (Python frontend).

    ros2 launch acbb_ros spindle.launch.py rig:=true

The same arguments and nodes as spindle.launch.xml: monitor.launch.py included
for /spindle/front and /spindle/rear.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration

PACKAGE = 'acbb_ros'
NAMESPACES = ('/spindle/front', '/spindle/rear')


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    arguments = [
        DeclareLaunchArgument(
            'params_file', default_value=os.path.join(share, 'config', 'monitor.yaml')
        ),
        DeclareLaunchArgument('rig', default_value='false'),
    ]
    bearings = [
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(os.path.join(share, 'launch', 'monitor.launch.py')),
            launch_arguments={
                'namespace': namespace,
                'params_file': LaunchConfiguration('params_file'),
                'rig': LaunchConfiguration('rig'),
            }.items(),
        )
        for namespace in NAMESPACES
    ]
    return LaunchDescription([*arguments, *bearings])
