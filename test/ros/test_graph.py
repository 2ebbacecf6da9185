"""loadshare_graph: the node table shared with the launch file, and clean shutdown of every
process on success, on timeout and on Ctrl-C (no orphans)."""

from __future__ import annotations

import importlib.util
import signal
import subprocess
import sys
import time

import psutil
import yaml
from conftest import ROOT

from loadshare_ros.demo import publish_scene
from loadshare_ros.node_table import NODES, launch_nodes


def test_launch_file_starts_the_node_table():
    spec = importlib.util.spec_from_file_location("launch_file", ROOT / "launch" / "loadshare.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # needs no launch package: that is imported when launching
    assert module.launch_nodes is launch_nodes
    assert [n["executable"] for n in launch_nodes()] == [n.executable for n in NODES]
    assert all(n["namespace"] == "/loadshare" for n in launch_nodes())


def start_graph(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "loadshare_ros.graph", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def children_when_up(graph: subprocess.Popen, count: int = len(NODES),
                     timeout: float = 30.0) -> list[psutil.Process]:
    """The graph's child processes once ``count`` nodes have started."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = psutil.Process(graph.pid).children(recursive=True)
        if len(kids) >= count:
            return kids
        time.sleep(0.2)
    raise AssertionError("the graph did not start its nodes")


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
    out, _ = graph.communicate(timeout=60)
    assert graph.returncode == 1 and "no decision" in out
    assert_no_orphans(kids)


def test_graph_ctrl_c_stops_every_node():
    graph = start_graph("--timeout", "120")
    kids = children_when_up(graph)
    time.sleep(2.0)
    graph.send_signal(signal.SIGINT)
    out, _ = graph.communicate(timeout=60)
    assert graph.returncode == 130, out
    assert_no_orphans(kids)


def test_composed_graph_runs_the_nodes_in_one_process(ros_node):
    graph = start_graph("--timeout", "60", "--nodes", "qp_postplanner", "--composed")
    time.sleep(1.0)
    assert not psutil.Process(graph.pid).children(recursive=True)  # no node process
    scene = yaml.safe_load((ROOT / "config" / "example_scene.yaml").read_text())
    publish_scene(ros_node, scene)
    out, _ = graph.communicate(timeout=90)
    assert graph.returncode == 0, out
    assert f"ranked            : {len(scene['grasp_candidates'])} (best first)" in out
