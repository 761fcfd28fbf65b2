"""
A whole team: `ros2 launch sample_consensus team.launch.py config:=... [agents:=N] ...`.

The supervisor and the agent processes are launch_ros Nodes with the config's effective
parameters (file plus overrides, as `sample-consensus run` gives them). The launch ends when the
supervisor ends, with its outcome: a failed run (nonzero exit) fails the launch and ends every
agent and the recorder; after a finished run they end by themselves.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler,
                            SetEnvironmentVariable)
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from sample_consensus.config import load_config
from sample_consensus.launch import agent_groups, agent_namespace, discovery_profile

PACKAGE = 'sample_consensus'
ARGUMENTS = {
    'config': (
        'parameter file of the experiment (default: the paper\'s Example 1)',
        os.path.join(get_package_share_directory(PACKAGE), 'config', 'example1.yaml'),
    ),
    'agents': ('number of agents, overriding the config (empty: the config\'s)', ''),
    'agents_per_process': ('agents hosted by each agent process', '1'),
    'namespace': (
        'namespace pattern of each agent process, e.g. robot_{i} ({i}: its first '
        'agent; empty: none)',
        '',
    ),
    'record': ('rosbag2 (MCAP) folder to record every topic into (empty: no recorder)', ''),
    'out_dir': (
        'folder for the supervisor\'s summary.json and trajectories.npz (empty: none)',
        '',
    ),
}


class RunFailed(RuntimeError):
    """Raised in the launch when the supervisor fails, so that the launch exits nonzero."""


def _end_with_the_supervisor(event, context):
    """
    Fail the launch when the run failed; after a success let the team end by itself.

    A failure shuts the launch down (every agent and the recorder are ended); after a success they
    end on the run status "finished", and the launch once all have.
    """
    if event.returncode != 0:
        raise RunFailed(f'supervisor exited with {event.returncode}: the run failed')
    return []


def _team(context):
    value = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    config = load_config(value['config'], agents=int(value['agents']) if value['agents'] else None)
    parameters = config.ros_parameters()
    recorder = []
    if value['record']:
        recorder = [Node(package=PACKAGE, executable='recorder', output='screen',
                         parameters=[{'bag': os.path.abspath(value['record'])}])]
    outputs = {'out_dir': os.path.abspath(value['out_dir'])} if value['out_dir'] else {}
    observers = {'observers': ['recorder']} if recorder else {}
    supervisor = Node(package=PACKAGE, executable='supervisor', output='screen',
                      parameters=[parameters, {**outputs, **observers}])
    agents = []
    for ids in agent_groups(list(range(config.agents)), int(value['agents_per_process'])):
        namespace = agent_namespace(value['namespace'], ids[0]) if value['namespace'] else ''
        agents.append(
            Node(
                package=PACKAGE,
                executable='agent',
                namespace=namespace,
                output='screen',
                arguments=['--ids', ','.join(map(str, ids))],
                parameters=[parameters],
            )
        )
    handler = RegisterEventHandler(OnProcessExit(target_action=supervisor,
                                                 on_exit=_end_with_the_supervisor))
    return [*recorder, supervisor, *agents, handler]


def generate_launch_description():
    # the launcher's Fast DDS profile (more initial announcements: no late discovery of a peer)
    profile = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', str(discovery_profile('shm')))
    return LaunchDescription([
        SetEnvironmentVariable('FASTRTPS_DEFAULT_PROFILES_FILE', profile),
        *(DeclareLaunchArgument(name, default_value=default, description=description)
          for name, (description, default) in ARGUMENTS.items()),
        OpaqueFunction(function=_team),
    ])
