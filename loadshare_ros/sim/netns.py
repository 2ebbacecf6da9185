"""A two-host cell on one Linux machine, for the two-host test and bench (infrastructure, not a
node; ROS-free): the camera host and the planner host are two network namespaces joined by a
veth pair, each with its own address, loopback and Fast DDS profile
(config/fastdds_camera_host.xml, config/fastdds_planner_host.xml). Root only.

    with Cell() as cell:
        subprocess.run(cell.camera.command(["python", "-m", "loadshare_ros.nodes.cloud_filter"]))
        cell.wire()   # the veth's byte and packet counters, camera -> planner and back

Each cell takes a slot of its own (a lock file, as test/conftest.py does for domain ids): its
namespaces, its devices and its /30 subnet 10.231.<slot>.0 are unique among the cells on the
machine, so parallel runs never share one. Leaving the ``with`` (or ``close()``) kills what is
still running in its namespaces and deletes them, the veth pair with them; a cell left behind by
a killed run is deleted by the next one that takes its slot.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from loadshare_ros.node_table import share_dir

SUBNET = "10.231"  # 10.231.<slot>.0/30: .1 the camera host, .2 the planner host
SLOTS = 256
ROLES = ("camera", "planner")
# the variable each host's profile reads the other host's address from
PEER_VARIABLES = {"camera": "LOADSHARE_PLANNER_HOST", "planner": "LOADSHARE_CAMERA_HOST"}


class CellError(RuntimeError):
    """The cell cannot be built here (not root, no ``ip``, no network namespaces)."""


def unavailable() -> str | None:
    """Why no cell can be built on this machine, or None if one can (a probe namespace is
    created and deleted)."""
    if not os.path.isdir("/proc/self/ns") or not os.path.exists("/proc/self/ns/net"):
        return "no Linux network namespaces on this system"
    if os.geteuid() != 0:
        return f"network namespaces need root (ip netns add); running as uid {os.geteuid()}"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) on PATH"
    probe = f"lsprobe{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise CellError(f"ip {' '.join(args)}: {proc.stderr.strip()}")
    return proc


@dataclass(frozen=True)
class Host:
    """One host of a cell: its namespace, its end of the veth pair, its address, the other
    host's address and its Fast DDS profile."""

    role: str
    netns: str
    device: str
    address: str
    peer: str
    profile: Path

    def env(self) -> dict[str, str]:
        """The DDS environment of a process on this host: its profile, the other host's
        address for it, and discovery as the profile says (no rmw_fastrtps additions)."""
        return {
            "FASTRTPS_DEFAULT_PROFILES_FILE": str(self.profile),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
            PEER_VARIABLES[self.role]: self.peer,
        }

    def command(self, cmd: list[str]) -> list[str]:
        """``cmd`` run on this host with its DDS environment (``ip netns exec`` execs it: the
        process keeps the caller's pid, process group and session)."""
        return ["ip", "netns", "exec", self.netns, "env", *(f"{k}={v}" for k, v in self.env().items()), *cmd]

    def counters(self) -> dict[str, int]:
        """This end of the veth pair's counters: tx/rx bytes and packets."""
        out = json.loads(_ip("-n", self.netns, "-s", "-j", "link", "show", "dev", self.device).stdout)
        stats = out[0]["stats64"]
        return {
            f"{way}_{unit}": int(stats[way][unit]) for way in ("tx", "rx") for unit in ("bytes", "packets")
        }

    def pids(self) -> list[int]:
        proc = _ip("netns", "pids", self.netns, check=False)
        return [int(p) for p in proc.stdout.split()] if proc.returncode == 0 else []


class Cell:
    """Two network namespaces joined by a veth pair; see the module's doc.

    ``Cell()`` builds a new one in a free slot (raises ``CellError`` where it cannot);
    ``Cell.attach(slot)`` describes one another process built, without owning it.
    """

    def __init__(self, slot: int | None = None, *, build: bool = True) -> None:
        self._lock = None
        if slot is None:
            slot = self._take_slot()
        self.slot = slot
        a, b = f"{SUBNET}.{slot}.1", f"{SUBNET}.{slot}.2"
        config = share_dir() / "config"
        self.camera = Host("camera", f"ls{slot}cam", f"ls{slot}c", a, b, config / "fastdds_camera_host.xml")
        self.planner = Host(
            "planner", f"ls{slot}plan", f"ls{slot}p", b, a, config / "fastdds_planner_host.xml"
        )
        self._owner = build
        if build:
            try:
                self._build()
            except BaseException:
                self.close()
                raise

    @classmethod
    def attach(cls, slot: int) -> Cell:
        return cls(slot, build=False)

    @property
    def hosts(self) -> tuple[Host, Host]:
        return self.camera, self.planner

    def _take_slot(self) -> int:
        for slot in range(SLOTS):
            handle = open(f"/tmp/loadshare_ros_cell_{slot}.lock", "w")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            self._lock = handle  # held until close()
            return slot
        raise CellError(f"no free cell slot in 0..{SLOTS - 1}")

    def _build(self) -> None:
        if os.geteuid() != 0:
            raise CellError(f"network namespaces need root (ip netns add); running as uid {os.geteuid()}")
        existing = _ip("netns", "list").stdout
        for host in self.hosts:  # left by a run that was killed: its slot's lock is free again
            if host.netns in existing.split():
                self._delete(host)
        for host in self.hosts:
            _ip("netns", "add", host.netns)
        _ip(
            "link",
            "add",
            self.camera.device,
            "netns",
            self.camera.netns,
            "type",
            "veth",
            "peer",
            "name",
            self.planner.device,
            "netns",
            self.planner.netns,
        )
        for host in self.hosts:
            _ip("-n", host.netns, "addr", "add", f"{host.address}/30", "dev", host.device)
            _ip("-n", host.netns, "link", "set", "lo", "up")
            _ip("-n", host.netns, "link", "set", host.device, "up")
        # Fast DDS announces the addresses of the interfaces that are up when a process starts,
        # and looks no more: one started before the link is up cannot be reached over it
        deadline = time.monotonic() + 10.0
        while not all(self._up(h) for h in self.hosts):
            if time.monotonic() > deadline:
                raise CellError("the veth pair did not come up within 10 s")
            time.sleep(0.02)

    @staticmethod
    def _up(host: Host) -> bool:
        out = json.loads(_ip("-n", host.netns, "-j", "link", "show", "dev", host.device).stdout)
        return out[0].get("operstate") == "UP"

    def wire(self) -> dict[str, int]:
        """Bytes and packets on the veth pair so far, each way ("camera_to_planner_bytes" ...)."""
        c = self.camera.counters()
        return {
            "camera_to_planner_bytes": c["tx_bytes"],
            "camera_to_planner_packets": c["tx_packets"],
            "planner_to_camera_bytes": c["rx_bytes"],
            "planner_to_camera_packets": c["rx_packets"],
        }

    def close(self) -> None:
        """Kill what still runs in the cell, delete its namespaces (and so the veth pair)."""
        if self._owner:
            for host in self.hosts:
                self._delete(host)
            self._owner = False
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    @staticmethod
    def _delete(host: Host) -> None:
        # every process in the cell's namespaces was started into it by this cell's user
        # (twice empty: a process being started by ``ip netns exec`` enters a moment later)
        deadline, empty = time.monotonic() + 10.0, 0
        while empty < 2 and time.monotonic() < deadline:
            pids = host.pids()
            empty = 0 if pids else empty + 1
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(0.05)
        _ip("netns", "del", host.netns, check=False)

    def __enter__(self) -> Cell:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
