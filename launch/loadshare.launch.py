"""Launch the loadshare_ros graph on a real Jazzy install:

    ros2 launch loadshare_ros loadshare.launch.py camera_topic:=/kinect/depth/points

The nodes and their parameter file come from loadshare_ros.node_table, the same plain data that
`loadshare_graph` reads, so the two cannot drift apart. Export FASTRTPS_DEFAULT_PROFILES_FILE
(config/fastdds_shm.xml) first: large clouds need the shared-memory transport.
"""

from loadshare_ros.node_table import launch_nodes


def generate_launch_description():
    # Imported here so that the node table above stays testable without the launch packages.
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.substitutions import FindPackageShare

    camera = LaunchConfiguration("camera_topic")
    params = LaunchConfiguration("params_file")
    default_params = [FindPackageShare("loadshare_ros"), "/config/loadshare.yaml"]
    actions = [
        DeclareLaunchArgument("camera_topic", default_value="/camera/depth/points",
                              description="the depth camera's PointCloud2 topic"),
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="the loadshare_ros parameter file"),
    ]
    for spec in launch_nodes():
        remappings = [(spec["camera_remap"], camera)] if spec["camera_remap"] else []
        actions.append(Node(package="loadshare_ros", executable=spec["executable"],
                            namespace=spec["namespace"], parameters=[params],
                            remappings=remappings, prefix=spec["prefix"], output="screen"))
    return LaunchDescription(actions)
