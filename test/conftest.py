"""Test set-up shared by every suite.

DDS isolation: each pytest process takes a ROS_DOMAIN_ID of its own (held by a lock file, so
parallel runs on one machine never share one) and keeps discovery on localhost; the Fast DDS
shared-memory profile shipped in config/ is used as in production.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from loadshare_ros.processes import PARENT_ENV, stop_stuck

ROOT = Path(__file__).resolve().parents[1]
REAL_DATA = ROOT / "test" / "data" / "real"
PARAMS_FILE = ROOT / "config" / "loadshare.yaml"


def _take_domain_id() -> int:
    for domain in range(1, 101):
        handle = open(f"/tmp/loadshare_ros_domain_{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        globals()["_DOMAIN_LOCK"] = handle  # held for the life of this process
        return domain
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..100")


if "LOADSHARE_TEST_DOMAIN_TAKEN" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(_take_domain_id())
    os.environ["LOADSHARE_TEST_DOMAIN_TAKEN"] = "1"
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# every node and graph a test starts dies with this process, even when it is killed with SIGKILL
os.environ[PARENT_ENV] = str(os.getpid())
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config" / "fastdds_shm.xml"))
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))


@pytest.fixture(scope="session")
def rclpy_context():
    """rclpy initialised once for the test process."""
    import rclpy

    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture
def ros_node(rclpy_context, request):
    """A plain rclpy node for the test to publish and subscribe with."""
    import rclpy

    node = rclpy.create_node(
        f"test_{request.node.name[:40]}".replace("[", "_")
        .replace("]", "_")
        .replace("-", "_")
        .replace(".", "_")
    )
    yield node
    node.destroy_node()


class NodeProcess:
    """A loadshare_ros node in its own process, as ``ros2 run`` would start it."""

    def __init__(self, module: str, *ros_args: str, params_file: Path | None = PARAMS_FILE):
        args = [sys.executable, "-m", f"loadshare_ros.nodes.{module}", "--ros-args"]
        if params_file is not None:
            args += ["--params-file", str(params_file)]
        args += list(ros_args)
        self.proc = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT
        )
        self.output = ""

    def stop(self, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            stop_stuck(self.proc, timeout)  # one that hangs puts its stacks in its output
        self.output = self.proc.stdout.read()
        return self.proc.returncode


@pytest.fixture
def start_node():
    """start_node(module, *ros_args) -> NodeProcess; every process is stopped at teardown."""
    procs: list[NodeProcess] = []

    def start(module: str, *ros_args: str, params_file: Path | None = PARAMS_FILE) -> NodeProcess:
        proc = NodeProcess(module, *ros_args, params_file=params_file)
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        proc.stop()


def spin_until(node, predicate, timeout: float = 20.0) -> bool:
    """Spin ``node`` until ``predicate()`` is true or ``timeout`` seconds pass."""
    import rclpy

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if predicate():
            return True
    return False
