"""loadshare_graph: the node table shared with the launch file, clean shutdown of every process
on success, on timeout, on Ctrl-C and when a node dies (no orphans), and the lossless replay's
QoS."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
import types

import psutil
import yaml
from conftest import ROOT, spin_until

from loadshare_ros.demo import publish_scene
from loadshare_ros.graph import node_command
from loadshare_ros.node_table import CAMERA_TOPIC, NAMESPACE, NODES, launch_nodes

TARGET = f"{NAMESPACE}/target_cloud"


class Recorded:
    """Stands in for a launch class (the index has no launch wheels): records its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def test_launch_file_starts_the_node_table(monkeypatch):
    spec = importlib.util.spec_from_file_location("launch_file", ROOT / "launch" / "loadshare.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # needs no launch package: that is imported when launching
    assert module.launch_nodes is launch_nodes
    assert [n["executable"] for n in launch_nodes()] == [n.executable for n in NODES]
    # generate_launch_description() with recording stand-ins for the launch classes
    fakes = {
        "launch": ["LaunchDescription"],
        "launch.actions": ["DeclareLaunchArgument"],
        "launch.substitutions": ["LaunchConfiguration"],
        "launch_ros.actions": ["Node"],
        "launch_ros.parameter_descriptions": ["ParameterValue"],
        "launch_ros.substitutions": ["FindPackageShare"],
    }
    for name, classes in fakes.items():
        fake = types.ModuleType(name)
        for cls in classes:
            setattr(fake, cls, type(cls, (Recorded,), {}))
        monkeypatch.setitem(sys.modules, name, fake)
    monkeypatch.setitem(sys.modules, "launch_ros", types.ModuleType("launch_ros"))
    actions = module.generate_launch_description().args[0]
    declared = {
        a.args[0]: a.kwargs["default_value"] for a in actions if type(a).__name__ == "DeclareLaunchArgument"
    }
    assert declared["namespace"] == "loadshare"  # relative: a pushed namespace prefixes it
    assert declared["camera_topic"] == CAMERA_TOPIC and declared["use_sim_time"] == "false"
    assert "params_file" in declared
    nodes = [a.kwargs for a in actions if type(a).__name__ == "Node"]
    assert [n["executable"] for n in nodes] == [e.executable for e in NODES]
    assert declared["respawn"] == "true" and declared["state_dir"].endswith("loadshare_ros")
    for node, entry in zip(nodes, NODES):
        assert node["namespace"].args == ("namespace",)
        assert node["respawn"].args == ("respawn",) and node["respawn_delay"] > 0
        params, sim_time, *state = node["parameters"]
        assert params.args == ("params_file",)
        assert sim_time["use_sim_time"].args[0].args == ("use_sim_time",)
        # the detector's latched object survives a respawn, one file per namespace
        assert bool(state) == (entry.executable == "human_grasp_detector")
        if state:
            folder, _, namespace, name = state[0]["state_file"]
            assert folder.args == ("state_dir",) and namespace.args == ("namespace",)
            assert name == "_human_grasp_detector.npz"
        camera = [("camera_topic",)] if entry.reads_camera else []
        assert [r[1].args for r in node["remappings"]] == camera
    # the planners yield the CPU to the perception nodes, in the launch file as in loadshare_graph
    # and every node with single-threaded numpy
    env = "env OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1"
    prefixes = {n["executable"]: n["prefix"] for n in launch_nodes()}
    idle = f"{env} LOADSHARE_SCHED_IDLE=1"
    assert prefixes == {
        "cloud_filter": env,
        "human_grasp_detector": env,
        "ega_preplanner": idle,
        "qp_postplanner": idle,
        "arm_executor": idle,
    }
    for entry in NODES:
        command = node_command(entry, [], [])
        assert " ".join(command).startswith(prefixes[entry.executable] + " " + sys.executable)


def start_graph(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "loadshare_ros.graph", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def children_when_up(
    graph: subprocess.Popen, count: int = len(NODES), timeout: float = 30.0
) -> list[psutil.Process]:
    """The graph's child processes once ``count`` nodes have started."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = psutil.Process(graph.pid).children(recursive=True)
        if len(kids) >= count:
            return kids
        time.sleep(0.2)
    raise AssertionError("the graph did not start its nodes")


def spin_until_true(predicate, timeout: float) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds pass (no ROS node involved)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def assert_no_orphans(kids: list[psutil.Process]) -> None:
    gone, alive = psutil.wait_procs(kids, timeout=5)
    assert not alive, [p.cmdline() for p in alive]


def test_graph_ranks_the_example_scene_and_exits_cleanly(ros_node, tmp_path):
    report = tmp_path / "report.png"
    graph = start_graph("--timeout", "60", "--report", str(report), "--nodes", "qp_postplanner")
    kids = children_when_up(graph, count=1)
    scene = yaml.safe_load((ROOT / "config" / "example_scene.yaml").read_text())
    publish_scene(ros_node, scene)
    out, _ = graph.communicate(timeout=90)
    assert graph.returncode == 0, out
    assert "ranked" in out and "best first" in out and f"{len(scene['grasp_candidates'])}" in out
    assert report.exists() and report.stat().st_size > 10_000
    assert_no_orphans(kids)


def test_graph_timeout_stops_every_node():
    graph = start_graph("--timeout", "3")
    kids = children_when_up(graph)
    # the prefix took effect: the planners' processes run under SCHED_IDLE, the others not, all
    # in the graph's session (one autogroup: the policy ranks them against cloud_filter)
    # (a process exec'ing from its prefix to python shows an empty command line for a moment)
    assert spin_until_true(lambda: all(p.cmdline()[:1] == [sys.executable] for p in kids), timeout=10)
    module = {p.cmdline()[p.cmdline().index("-m") + 1]: p.pid for p in kids}

    # (the thread that runs the callbacks, once the node is built: a respawned planner starts at
    # the ordinary policy, and the middleware's threads stay there)
    def policies() -> dict[str, tuple[int, set[int]]]:
        def threads(pid: int) -> set[int]:
            return {os.sched_getscheduler(int(t)) for t in os.listdir(f"/proc/{pid}/task") if int(t) != pid}

        return {
            name.rsplit(".", 1)[1]: (os.sched_getscheduler(pid), threads(pid)) for name, pid in module.items()
        }

    want = {n.executable: (os.SCHED_IDLE if n.idle else os.SCHED_OTHER, {os.SCHED_OTHER}) for n in NODES}
    assert spin_until_true(lambda: policies() == want, timeout=20), policies()
    assert {os.getsid(p.pid) for p in kids} == {os.getsid(graph.pid)}
    assert all(os.getpgid(p.pid) == p.pid for p in kids)  # each its own group, stopped as one
    out, _ = graph.communicate(timeout=60)
    assert graph.returncode == 1 and "no decision" in out
    assert "no selected_grasp, joint_trajectory received" in out  # what never came
    assert_no_orphans(kids)


def test_graph_ctrl_c_stops_every_node():
    graph = start_graph("--timeout", "120")
    kids = children_when_up(graph)
    time.sleep(2.0)
    graph.send_signal(signal.SIGINT)
    out, _ = graph.communicate(timeout=60)
    assert graph.returncode == 130, out
    assert_no_orphans(kids)


def test_a_graph_killed_with_sigkill_takes_its_nodes_with_it():
    # SIGKILL runs none of the graph's clean-up: the kernel stops the nodes (before, they ran on)
    graph = start_graph("--timeout", "120")
    kids = children_when_up(graph)
    time.sleep(2.0)  # the nodes are past their imports
    graph.kill()
    graph.communicate(timeout=10)
    assert_no_orphans(kids)


def test_a_graph_dies_with_the_process_that_started_it():
    # a test runner killed with SIGKILL: its graph (and so its nodes) must not outlive it
    launcher = (
        "import subprocess, sys, time\n"
        "from loadshare_ros.processes import child_env\n"
        "graph = subprocess.Popen([sys.executable, '-m', 'loadshare_ros.graph', '--timeout', '120'],"
        " env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n"
        "time.sleep(120)\n"
    )
    runner = subprocess.Popen([sys.executable, "-c", launcher], cwd=ROOT)
    kids = children_when_up(runner, count=1 + len(NODES))  # the graph and its nodes
    time.sleep(2.0)
    runner.kill()
    runner.wait(timeout=10)
    gone, alive = psutil.wait_procs(kids, timeout=20)  # the graph stops its nodes, then itself
    assert not alive, [p.cmdline() for p in alive]


def test_composed_graph_runs_the_nodes_in_one_process(ros_node):
    graph = start_graph("--timeout", "60", "--nodes", "qp_postplanner", "--composed")
    time.sleep(1.0)
    assert not psutil.Process(graph.pid).children(recursive=True)  # no node process
    scene = yaml.safe_load((ROOT / "config" / "example_scene.yaml").read_text())
    publish_scene(ros_node, scene)
    out, _ = graph.communicate(timeout=90)
    assert graph.returncode == 0, out
    assert f"ranked            : {len(scene['grasp_candidates'])} (best first)" in out


def test_graph_stops_when_a_node_dies(ros_node):
    graph = start_graph("--timeout", "120")
    kids = children_when_up(graph)
    assert spin_until(
        ros_node,
        lambda: (
            len([n for n, ns in ros_node.get_node_names_and_namespaces() if ns == NAMESPACE]) >= len(NODES)
        ),
        timeout=60,
    )
    time.sleep(5.0)  # the graph's own discovery of them, usually: then it is waiting for a decision
    victim = next(p for p in kids if "loadshare_ros.nodes.ega_preplanner" in " ".join(p.cmdline()))
    victim.kill()
    out, _ = graph.communicate(timeout=60)
    # 3 while it waits for the decision; 2 if its own discovery of the nodes was not done yet
    expected = {
        3: "ega_preplanner stopped before the graph decided: exit code -9",
        2: "ega_preplanner exited during start-up: exit code -9",
    }
    assert expected.get(graph.returncode, "no such exit code") in out, out
    assert_no_orphans(kids)


def test_replay_makes_the_per_frame_topics_reliable_with_a_queue(start_node, ros_node):
    """What loadshare_graph --bag passes to the nodes, checked on the running nodes' endpoints,
    and the example in docs/deployment.md lists the same overrides."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import ReliabilityPolicy

    from loadshare_ros.graph import REPLAY_DEPTH, replay_overrides

    overrides = replay_overrides(CAMERA_TOPIC)
    start_node("cloud_filter", *overrides)
    start_node("human_grasp_detector", *overrides)
    endpoints = {
        ("sub", CAMERA_TOPIC): lambda: ros_node.get_subscriptions_info_by_topic(CAMERA_TOPIC),
        ("pub", TARGET): lambda: ros_node.get_publishers_info_by_topic(TARGET),
        ("sub", TARGET): lambda: [
            i
            for i in ros_node.get_subscriptions_info_by_topic(TARGET)
            if i.node_name == "human_grasp_detector"
        ],
    }
    assert spin_until(ros_node, lambda: all(get() for get in endpoints.values()), timeout=30)
    for key, get in endpoints.items():
        (info,) = get()
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE, key
    # the queue's depth is not discovered (it is the reader's and writer's own): ask the nodes
    depths = {
        "cloud_filter": [
            f"qos_overrides.{CAMERA_TOPIC}.subscription.depth",
            f"qos_overrides.{TARGET}.publisher.depth",
        ],
        "human_grasp_detector": [f"qos_overrides.{TARGET}.subscription.depth"],
    }
    for node, names in depths.items():
        client = ros_node.create_client(GetParameters, f"{NAMESPACE}/{node}/get_parameters")
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(GetParameters.Request(names=names))
        assert spin_until(ros_node, future.done)
        assert [v.integer_value for v in future.result().values] == [REPLAY_DEPTH] * len(names), node
    example = (ROOT / "docs" / "deployment.md").read_text()
    for name in overrides[1::2]:
        if ".reliability:=" in name or ".depth:=" in name:
            assert name in example, name


BROKEN_GRAPH = """
import sys
import loadshare_ros.graph as graph
from rclpy.node import Node

class Broken(Node):  # on the graph as the post-planner, then its timer callback raises
    def __init__(self):
        super().__init__("qp_postplanner", namespace="/loadshare")
        self.create_timer(3.0, self.fail)

    def fail(self):
        raise RuntimeError("a bug in a callback")

graph.composed_nodes = lambda entries: [Broken()]
sys.exit(graph.main(["--composed", "--nodes", "qp_postplanner", "--timeout", "60"]))
"""


def test_composed_graph_stops_when_a_callback_raises():
    proc = subprocess.run(
        [sys.executable, "-c", BROKEN_GRAPH], cwd=ROOT, capture_output=True, text=True, timeout=90
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode in (2, 3), out  # during start-up or while waiting for the decision
    assert "the composed graph" in out and "a bug in a callback" in out


def test_replay_loss_compares_cloud_filter_with_the_recording():
    from loadshare_ros.graph import replay_loss

    bag = ROOT / "bags" / "table_pose1"
    assert replay_loss((0, "ok", {"count.clouds": "30"}), bag) is None
    assert "processed 29 of the recording's 30 clouds" in replay_loss((0, "ok", {"count.clouds": "29"}), bag)
    assert "processed 0 of" in replay_loss(None, bag)
