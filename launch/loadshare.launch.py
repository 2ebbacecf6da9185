"""Launch the loadshare_ros graph on a real Jazzy install:

    ros2 launch loadshare_ros loadshare.launch.py camera_topic:=/kinect/depth/points

Arguments: ``camera_topic`` (the depth camera's PointCloud2), ``params_file``, ``namespace``
(relative, default ``loadshare``: inside a PushRosNamespace or a group the nodes land under it),
``use_sim_time`` (true when a bag player publishes /clock), ``respawn`` (start a node that died
again, after a second) and ``state_dir`` (where the detector keeps its latched object, so that a
respawned detector resumes mid-lift; one folder per graph). The nodes and their parameter file
come from loadshare_ros.node_table, the same plain data that `loadshare_graph` reads, so the two
cannot drift apart. Export FASTRTPS_DEFAULT_PROFILES_FILE (config/fastdds_shm.xml) first: large
clouds need the shared-memory transport.
"""

import os

from loadshare_ros.node_table import CAMERA_TOPIC, NAMESPACE, launch_nodes

RESPAWN_DELAY = 1.0  # [s]

ARGUMENTS = {
    "camera_topic": (CAMERA_TOPIC, "the depth camera's PointCloud2 topic"),
    "params_file": (None, "the loadshare_ros parameter file (default: the package's config/loadshare.yaml)"),
    "namespace": (NAMESPACE.lstrip("/"), "the nodes' namespace, relative to any pushed namespace"),
    "use_sim_time": ("false", "take time from /clock (a bag played with --clock)"),
    "respawn": ("true", "start a node that died again"),
    "state_dir": (
        os.path.join(os.environ.get("ROS_HOME", os.path.expanduser("~/.ros")), "loadshare_ros"),
        "folder of the detector's state file (its latched object survives a respawn)",
    ),
}


def generate_launch_description():
    # Imported here so that the node table above stays testable without the launch packages.
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.parameter_descriptions import ParameterValue
    from launch_ros.substitutions import FindPackageShare

    defaults = {"params_file": [FindPackageShare("loadshare_ros"), "/config/loadshare.yaml"]}
    actions = [
        DeclareLaunchArgument(name, default_value=defaults.get(name, default), description=text)
        for name, (default, text) in ARGUMENTS.items()
    ]
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}
    sim_time = {"use_sim_time": ParameterValue(arg["use_sim_time"], value_type=bool)}
    for spec in launch_nodes():
        remappings = [(spec["camera_remap"], arg["camera_topic"])] if spec["camera_remap"] else []
        parameters = [arg["params_file"], sim_time]
        if spec["keeps_state"]:
            parameters.append(
                {"state_file": [arg["state_dir"], "/", arg["namespace"], f"_{spec['executable']}.npz"]}
            )
        actions.append(
            Node(
                package="loadshare_ros",
                executable=spec["executable"],
                namespace=arg["namespace"],
                parameters=parameters,
                remappings=remappings,
                prefix=spec["prefix"],
                output="screen",
                respawn=arg["respawn"],
                respawn_delay=RESPAWN_DELAY,
            )
        )
    return LaunchDescription(actions)
