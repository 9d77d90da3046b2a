"""Simulated arm, controller and recorder in one ``ros2 launch`` (full ROS 2 Jazzy installs).

    ros2 launch tsmc_ros sim.launch.py controller_type:=lsmc mode:=lockstep duration:=25.13

Three processes, started as ``tsmc experiment --backend ros`` starts them: ``recorder`` (node
``tsmc_recorder``, ``config/recorder.yaml``; unless ``record:=false``) and ``controller`` (node
``tsmc_controller``, ``config/controller.yaml`` then the law's ``config/<controller_type>.yaml``)
first; ``sim_driver`` (``config/sim_driver.yaml``) once the recorder has matched every topic of
the controller, so that the bag holds sample 0 of each. The config files are the installed ones
(``share/tsmc_ros/config``). When any of the three exits (the driver after ``duration`` s of sim
time, or a node refusing a bad parameter) the launch shuts down and the recorder closes its bag.
"""
from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.action import Action
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown
from launch.events.process import ProcessIO
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from tsmc_ros.tools.experiment import CONTROLLER_TOPICS
from tsmc_ros.core.controllers import CONTROLLER_TYPES
from tsmc_ros.io.arm import DEFAULT_ARM
from tsmc_ros.io.config import node_default
from tsmc_ros.nodes.node_cli import recorder_scheduling
from tsmc_ros.nodes.recorder import MATCHED_TEXT

PACKAGE = 'tsmc_ros'


def _drv(name: str) -> str:
    """A driver default as a launch value: config/sim_driver.yaml is its home."""
    return str(node_default('sim_driver', name))


def _ctrl(name: str) -> str:
    return str(node_default('tsmc_controller', name))


ARGUMENTS = [
    DeclareLaunchArgument('controller_type', default_value=_ctrl('controller_type'),
                          choices=list(CONTROLLER_TYPES),
                          description='control law; its gains come from config/<type>.yaml'),
    DeclareLaunchArgument('arm', default_value=DEFAULT_ARM,
                          description='arm: a shipped one (tsmc_arm, puma560) or the path of a '
                                      'folder with an arm.yaml; driver, controller and recorder '
                                      'all take it'),
    DeclareLaunchArgument('mode', default_value=_drv('mode'), choices=['lockstep', 'realtime'],
                          description='lockstep: wait for each command; realtime: 1 kHz '
                                      'wall clock'),
    DeclareLaunchArgument('duration', default_value=_drv('duration'),
                          description='sim time (s) after which the driver exits; 0 = forever'),
    DeclareLaunchArgument('record', default_value='true', choices=['true', 'false'],
                          description='record every topic of the package to an MCAP bag'),
    DeclareLaunchArgument('bag', default_value='',
                          description="bag directory; '' = tsmc_<date>-<time> in the working "
                                      'directory'),
    DeclareLaunchArgument('recorder_close_timeout', default_value='600.0',
                          description='s the recorder may take to close its bag at shutdown '
                                      'before launch kills it (its close is linear in the run: '
                                      'seconds for an hour of data; a killed recorder loses '
                                      'the bag index, see `tsmc recover`)'),
]


def config_file(name: str) -> str:
    """``share/tsmc_ros/config/<name>.yaml`` of the installed package."""
    return os.path.join(get_package_share_directory(PACKAGE), 'config', f'{name}.yaml')


class StartWhenMatched:
    """``on_stdout`` of the recorder: ``actions`` once it printed a matched publisher of every
    controller topic (what ``tsmc experiment`` waits for), else nothing."""

    def __init__(self, actions: list[Action]) -> None:
        self.actions = actions
        self.text = ''
        self.started = False

    def __call__(self, event: ProcessIO) -> list[Action] | None:
        if self.started:
            return None
        self.text += event.text.decode(errors='replace')
        if all(MATCHED_TEXT.format(topic=t, n='') in self.text for t in CONTROLLER_TOPICS):
            self.started = True
            return self.actions
        return None


def shutdown_on_exit(node: Node) -> RegisterEventHandler:
    return RegisterEventHandler(OnProcessExit(target_action=node,
                                              on_exit=[EmitEvent(event=Shutdown())]))


def nodes(context: LaunchContext) -> list[Action]:
    """The processes, from the launch arguments resolved in ``context``."""
    ctype = LaunchConfiguration('controller_type').perform(context)
    arm = LaunchConfiguration('arm').perform(context)
    mode = LaunchConfiguration('mode').perform(context)
    record = LaunchConfiguration('record').perform(context) == 'true'
    raw = LaunchConfiguration('duration').perform(context)
    try:
        duration = float(raw)
    except ValueError:
        raise ValueError(f'launch argument duration must be a number of seconds, got {raw!r}')
    driver = Node(
        package=PACKAGE, executable='sim_driver', name='sim_driver', output='screen',
        parameters=[config_file('sim_driver'),
                    {'arm': arm, 'mode': mode, 'duration': duration,
                     # the controller, and the recorder when there is one, before sample 0
                     'wait_for_subscribers': 2 if record else 1,
                     'wait_for_recorder': record}])
    controller = Node(
        package=PACKAGE, executable='controller', name='tsmc_controller', output='screen',
        # the law's gains: the node reads config/<type>.yaml itself, with the arm's design of it
        # on top (passing that file here would override the arm's)
        parameters=[config_file('controller'), {'controller_type': ctype, 'arm': arm}])
    start_driver = [driver, shutdown_on_exit(driver)]
    if not record:
        return [controller, shutdown_on_exit(controller), *start_driver]
    # launch sends SIGINT at shutdown, SIGTERM after sigterm_timeout, SIGKILL after
    # sigkill_timeout more (5 s + 5 s by default): far too short to finish a long bag, and the
    # recorder closes on the first signal anyway (a second one changes nothing)
    close_timeout = LaunchConfiguration('recorder_close_timeout')
    recorder = Node(
        package=PACKAGE, executable='recorder', name='tsmc_recorder', output='screen',
        sigterm_timeout=close_timeout, sigkill_timeout=close_timeout,
        parameters=[config_file('recorder'),
                    {'output': LaunchConfiguration('bag').perform(context),
                     'controller_type': ctype, 'run_name': ctype, 'arm': arm,
                     'scheduling': recorder_scheduling(mode)}])
    return [recorder, shutdown_on_exit(recorder), controller, shutdown_on_exit(controller),
            RegisterEventHandler(OnProcessIO(target_action=recorder,
                                             on_stdout=StartWhenMatched(start_driver)))]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([*ARGUMENTS, OpaqueFunction(function=nodes)])
