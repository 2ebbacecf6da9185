"""ament_python build of loadshare_ros (colcon build, then ros2 run loadshare_ros <exe>)."""

from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = "loadshare_ros"

# One console script per executable of the public interface (docs/interface.md).
EXECUTABLES = {
    "cloud_filter": "loadshare_ros.nodes.cloud_filter:main",
    "qp_postplanner": "loadshare_ros.nodes.qp_postplanner:main",
    "loadshare_graph": "loadshare_ros.graph:main",
    "human_grasp_detector": "loadshare_ros.nodes.human_grasp_detector:main",
    "arm_executor": "loadshare_ros.nodes.arm_executor:main",
    "ega_preplanner": "loadshare_ros.nodes.ega_preplanner:main",
    "bag_player": "loadshare_ros.nodes.bag_player:main",
    "make_scene_bag": "loadshare_ros.sim.make_scene_bag:main",
    "pcd_to_bag": "loadshare_ros.sim.pcd_to_bag:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    python_requires=">=3.11",  # subprocess.Popen(process_group=...)
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml") + glob("config/*.rviz")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
    ],
    # the C kernels of cloud_filter's chain (core/target.py and its stages): plain C on Python's API
    ext_modules=[
        Extension(
            f"{PACKAGE}.core._target", [f"{PACKAGE}/core/_target.c"], extra_compile_args=["-O3", "-std=c99"]
        )
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="loadshare_ros maintainers",
    maintainer_email="maintainers@loadshare.invalid",
    description="Grasp planning for load sharing in human-robot collaborative lifting.",
    license="BSD-3-Clause",
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
