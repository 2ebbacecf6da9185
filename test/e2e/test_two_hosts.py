"""The graph split across two hosts: two Linux network namespaces joined by a veth pair
(sim/netns.py), the camera host playing bags/box into cloud_filter, the planner host running the
other four nodes, DDS over UDP between them with each host's Fast DDS profile. The planner host
decides what one host decides, and the raw camera cloud never crosses the wire. Root only:
skipped, with the reason, where network namespaces cannot be made."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

from loadshare_ros.core.rosbag import BagReader
from loadshare_ros.node_table import CAMERA_TOPIC
from loadshare_ros.sim import netns
from loadshare_ros.sim.two_hosts import inside_command

BAG = ROOT / "bags" / "box"
RATE = "0.2"  # as test_bags.py: every frame reaches every node whatever the machine's load


@pytest.fixture(scope="module")
def cell():
    reason = netns.unavailable()
    if reason:
        pytest.skip(f"no two-host cell here: {reason}")
    with netns.Cell() as made:
        yield made


def test_a_failing_run_leaves_no_namespace_and_no_process():
    reason = netns.unavailable()
    if reason:
        pytest.skip(f"no two-host cell here: {reason}")
    procs = []
    with pytest.raises(RuntimeError, match="the run failed"), netns.Cell() as made:
        procs = [subprocess.Popen(host.command(["sleep", "60"])) for host in made.hosts]
        names = [host.netns for host in made.hosts]
        deadline = time.monotonic() + 5.0
        while not all(p.pid in h.pids() for p, h in zip(procs, made.hosts)) and time.monotonic() < deadline:
            time.sleep(0.01)
        raise RuntimeError("the run failed")
    assert all(p.wait(timeout=5) is not None for p in procs)
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
    assert not set(names) & set(listed)


def test_the_planner_host_decides_what_one_host_decides_and_no_raw_cloud_crosses(cell, tmp_path):
    one_host = subprocess.run(
        [
            sys.executable,
            "-m",
            "loadshare_ros.graph",
            "--bag",
            str(BAG),
            "--rate",
            RATE,
            "--timeout",
            "60",
            "--json",
            str(tmp_path / "one.json"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=100,
    )
    assert one_host.returncode == 0, one_host.stdout[-3000:] + one_host.stderr[-3000:]
    two = subprocess.run(
        inside_command(
            cell, ["--bag", str(BAG), "--rate", RATE, "--timeout", "60", "--json", str(tmp_path / "two.json")]
        ),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=100,
    )
    assert two.returncode == 0, two.stdout[-3000:] + two.stderr[-3000:]
    one, split = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("one", "two"))

    # the same decision: the replay is lossless on both, every stage deterministic
    np.testing.assert_allclose(split["ranked_grasps"][0], one["ranked_grasps"][0], atol=1e-6)
    np.testing.assert_allclose(split["ranked_costs"], one["ranked_costs"], rtol=1e-9)
    np.testing.assert_allclose(split["selected_grasp"][0], one["selected_grasp"][0], atol=1e-6)
    np.testing.assert_allclose(split["selected_grasp"][1], one["selected_grasp"][1], atol=1e-6)
    # IK stops once within its tolerance (1 mm), so grasps equal to 1e-6 give joints that may
    # differ by an iteration's step: 0.1 mrad is the same motion
    np.testing.assert_allclose(split["joint_trajectory"][2], one["joint_trajectory"][2], atol=1e-4)
    # every target crossed: the detector on the planner host took each one cloud_filter made
    cloud_filter, detector = (split["diagnostics"][n][2] for n in ("cloud_filter", "human_grasp_detector"))
    assert int(detector["count.clouds"]) == int(cloud_filter["count.targets"]) > 0

    # the camera topic's endpoints are all on the camera host: the player's and cloud_filter's
    ends = split["two_hosts"]["camera_topic"]
    assert {(e["node"], e["kind"]) for e in ends} >= {
        ("/loadshare/cloud_filter", "subscription"),
        ("/loadshare/bag_player", "publisher"),
    }, ends
    assert all(e["host"] == "camera" for e in ends), ends
    # and the wire carried less, camera to planner, than one raw cloud while all were played
    reader = BagReader(BAG)
    raw = [len(data) for _, _, data in reader.messages([CAMERA_TOPIC])]
    reader.close()
    crossed = split["two_hosts"]["wire"]["camera_to_planner_bytes"]
    print(
        f"camera -> planner {crossed / 1e6:.2f} MB while {len(raw)} raw clouds of {max(raw) / 1e6:.1f} MB "
        f"were played ({sum(raw) / 1e6:.0f} MB)"
    )
    assert 0 < crossed < min(raw)
