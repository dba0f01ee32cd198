"""Simulated qbmove robot + ILC controller from one parameters file.

    ros2 launch soft_ilc_ros soft_ilc_sim.launch.py params_file:=/path/to/paper_exp1.yaml namespace:=robot1

Both nodes read their section (``sim_driver:`` / ``controller:``) of the same file that
``soft-ilc simulate`` uses offline.  All topics are relative, so ``namespace`` places the whole robot.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'soft_ilc_ros'
DEFAULT_PARAMS = 'paper_exp1.yaml'


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', DEFAULT_PARAMS)
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    log_level = LaunchConfiguration('log_level')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 parameters YAML with sim_driver and controller sections'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of the robot (all topics are relative)'),
        DeclareLaunchArgument('log_level', default_value='info', description='ROS log level'),
        Node(package=PACKAGE, executable='sim_driver', name='sim_driver', namespace=namespace,
             parameters=[params_file], output='screen', emulate_tty=True,
             arguments=['--ros-args', '--log-level', log_level]),
        Node(package=PACKAGE, executable='controller', name='controller', namespace=namespace,
             parameters=[params_file], output='screen', emulate_tty=True,
             arguments=['--ros-args', '--log-level', log_level]),
    ])
