"""The ftquad system in one command: plant simulator, fault manager and path follower (and a recorder).

    ros2 launch ftquad_control ftquad.launch.py params_file:=/abs/path/config/paper.yaml
    ros2 launch ftquad_control ftquad.launch.py params_file:=... record:=runs/paper_bag

Arguments:
    params_file: the scenario's ROS 2 params file (default: this package's config/paper.yaml).
    record: bag directory for the MCAP recorder (ftquad_msgs_py bag_recorder); empty (default): no bag.
    exit_on_end: true (default): the plant exits when the run ends and launch shuts the others down
        (the launch's exit status is the plant's: 0 if the run completed); false: they keep running.
    markers: true (default): also start the markers node (/ftquad/markers for RViz/Foxglove);
        false: only the three nodes of the loop.
    composed: false (default): the fault manager and the path follower as two processes; true: both
        in one process (``ftquad_nodes``: same nodes, topics and results, one process fewer to wake
        per control tick).

Every node runs with use_sim_time (the plant owns /clock). ROS_DOMAIN_ID and
ROS_AUTOMATIC_DISCOVERY_RANGE come from the caller's environment, as for ros2 run.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory('ftquad_control'), 'config', 'paper.yaml')
    params_file = LaunchConfiguration('params_file')
    record = LaunchConfiguration('record')
    exit_on_end = LaunchConfiguration('exit_on_end')
    markers = LaunchConfiguration('markers')
    composed = LaunchConfiguration('composed')
    common = [params_file, {'use_sim_time': True}]
    plant = Node(package='ftquad_sim', executable='plant_simulator', name='plant_simulator', output='screen',
                 parameters=common + [{'sim.exit_on_end': PythonExpression(["'", exit_on_end, "' == 'true'"])}])
    separate = IfCondition(PythonExpression(["'", composed, "' != 'true'"]))
    nodes = [
        Node(package='ftquad_sim', executable='fault_manager', name='fault_manager', output='screen',
             parameters=common, condition=separate),
        Node(package='ftquad_control', executable='path_follower', name='path_follower', output='screen',
             parameters=common, condition=separate),
        # Both in one process; no name= (a __node remap would give the two nodes the same name).
        Node(package='ftquad_control', executable='ftquad_nodes', output='screen', parameters=common,
             condition=IfCondition(composed)),
        Node(package='ftquad_msgs_py', executable='bag_recorder', name='bag_recorder', output='screen',
             parameters=[{'use_sim_time': True, 'output': record}],
             condition=IfCondition(PythonExpression(["'", record, "' != ''"]))),
        Node(package='ftquad_control', executable='markers', name='markers', output='screen', parameters=common,
             condition=IfCondition(markers)),
    ]
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 params file of the scenario (absolute path)'),
        DeclareLaunchArgument('record', default_value='', description='bag directory; empty: no recording'),
        DeclareLaunchArgument('exit_on_end', default_value='true',
                              description='shut the system down when the plant ends the run'),
        DeclareLaunchArgument('markers', default_value='true',
                              description='start the markers node (/ftquad/markers for RViz/Foxglove)'),
        DeclareLaunchArgument('composed', default_value='false',
                              description='run the fault manager and the path follower in one process '
                                          '(ftquad_nodes)'),
        # The recorder and the fault manager start before the plant so no tick is missed (lockstep
        # waits for the fault manager anyway).
        *nodes,
        plant,
        RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=[EmitEvent(event=Shutdown(
            reason='the plant ended the run'))]), condition=IfCondition(exit_on_end)),
    ])
