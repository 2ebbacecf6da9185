"""The package builds with colcon and its executables start the way `ros2 run` resolves them:
ament_index_python's get_package_prefix, then <prefix>/lib/loadshare_ros/<executable>."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import ROOT, spin_until
from test_qp_postplanner import Inputs, Outputs, candidates, expected_ranking

COLCON = Path(sys.executable).with_name("colcon")


def installed_env(install: Path) -> dict[str, str]:
    """What sourcing install/setup.bash gives a Python package, without the source tree."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    prefix = install / "loadshare_ros"
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(filter(None, [str(prefix), env.get("AMENT_PREFIX_PATH")]))
    env["PYTHONPATH"] = str(site)
    return env


def ros2_run_path(env: dict[str, str], executable: str) -> Path:
    """Resolve an executable exactly as ros2run does, in a process with the installed env."""
    code = (
        "import os, sys; from ament_index_python.packages import get_package_prefix; "
        "print(os.path.join(get_package_prefix('loadshare_ros'), 'lib', 'loadshare_ros', sys.argv[1]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, executable], env=env, capture_output=True, text=True, check=True, cwd="/"
    )
    return Path(out.stdout.strip())


def test_colcon_build_and_ros2_run_qp_postplanner(tmp_path, ros_node):
    src = tmp_path / "src" / "loadshare_ros"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "build", "install", "log", "__pycache__", "bags", "*.so"
        ),
    )
    build = subprocess.run(
        [
            str(COLCON),
            "--log-base",
            str(tmp_path / "log"),
            "build",
            "--base-paths",
            str(tmp_path / "src"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout + build.stderr

    env = installed_env(tmp_path / "install")
    # colcon compiled cloud_filter's C kernels (the copy of the source tree has none built)
    kernel = subprocess.run(
        [sys.executable, "-c", "import loadshare_ros.core._target as m; print(m.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        cwd="/",
    )
    assert kernel.returncode == 0, kernel.stderr
    assert Path(kernel.stdout.strip()).is_relative_to(tmp_path / "install")
    # the arm executor finds the hand's URDF in the installed share directory
    urdf = subprocess.run(
        [sys.executable, "-c", "from loadshare_ros.core.arm import find_hand_urdf; print(find_hand_urdf())"],
        env=env,
        capture_output=True,
        text=True,
        cwd="/",
    )
    assert urdf.returncode == 0, urdf.stderr
    share = tmp_path / "install" / "loadshare_ros" / "share" / "loadshare_ros"
    assert Path(urdf.stdout.strip()) == share / "urdf" / "barrett_hand.urdf"
    exe = ros2_run_path(env, "qp_postplanner")
    assert exe == tmp_path / "install" / "loadshare_ros" / "lib" / "loadshare_ros" / "qp_postplanner"
    params = tmp_path / "install" / "loadshare_ros" / "share" / "loadshare_ros" / "config" / "loadshare.yaml"
    assert params.exists()

    proc = subprocess.Popen(
        [str(exe), "--ros-args", "--params-file", str(params)],
        env=env,
        cwd="/",
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        inputs, out = Inputs(ros_node), Outputs(ros_node)
        assert spin_until(ros_node, lambda: inputs.cands.get_subscription_count() > 0, 30)
        cand_pos, cand_quat = candidates()
        inputs.publish_all(cand_pos, cand_quat)
        ref = expected_ranking(cand_pos)
        assert spin_until(ros_node, lambda: out.costs and len(out.costs[-1].data) == len(ref.order))
        np.testing.assert_allclose(np.array(out.costs[-1].data), ref.costs[ref.order], rtol=1e-9)
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
        log = proc.stdout.read()
    assert "epsilon = 1.0" in log  # it read its parameters, from the installed params file
