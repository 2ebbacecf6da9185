"""The graph's node processes: started in this session (the idle policy ranks them against each
other only there), respawned when they die, stopped as process groups so that none is orphaned,
and asked to die with the process that started them when that one is killed (``SIGKILL`` runs no
clean-up of its own)."""

from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import subprocess
import sys
import tempfile
import time
from typing import IO

PARENT_ENV = "LOADSHARE_PARENT_PID"  # set by child_env(), read by die_with_parent()
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
STACKS_SIGNAL = signal.SIGUSR1  # kill -USR1 <pid>: a node prints its threads' stacks


def child_env() -> dict[str, str]:
    """This process's environment, asking a loadshare_ros child started with it to die with
    this process (``die_with_parent``). The kernel ties a child to the thread that forked it:
    start children from a thread that lives as long as they should."""
    return {**os.environ, PARENT_ENV: str(os.getpid())}


def die_with_parent() -> None:
    """Started with ``child_env()``: have the kernel send this process SIGTERM (which rclpy and
    the graph take as Ctrl-C) once its parent is gone, however it went.

    Called first thing in every main. Without it, a graph or a test runner killed with SIGKILL
    left its nodes running and publishing into the next run on the same domain. The variable is
    dropped so that this process's own children do not compare against the wrong parent.
    """
    parent = os.environ.pop(PARENT_ENV, None)
    if parent is None:
        return
    if ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG)")
    if os.getppid() != int(parent) and not _alive(int(parent)):  # it died before the request
        os.kill(os.getpid(), signal.SIGTERM)


def stacks_on_request() -> None:
    """Print every thread's Python stack to stderr on ``STACKS_SIGNAL``, from the C signal
    handler: it works while the main thread is stuck in a call that never returns to Python,
    which is what keeps a node from exiting on SIGINT."""
    faulthandler.register(STACKS_SIGNAL, all_threads=True)


def stop_stuck(proc: subprocess.Popen, grace: float) -> bool:
    """Wait ``grace`` seconds for ``proc``, sent SIGINT; one still running prints its stacks
    (``stacks_on_request``) and is killed, with its process group where it leads one
    (``process_group=0``: the nodes a graph started). Whether it exited by itself."""
    try:
        proc.wait(grace)
        return True
    except subprocess.TimeoutExpired:
        pass
    try:
        os.kill(proc.pid, STACKS_SIGNAL)
        proc.wait(1.0)  # the time to write the stacks; the handler does not end the process
    except (ProcessLookupError, subprocess.TimeoutExpired):
        pass
    try:
        leads = os.getpgid(proc.pid) == proc.pid
    except ProcessLookupError:
        leads = False
    if leads:
        _signal_group(proc, signal.SIGKILL)
    else:
        proc.kill()
    proc.wait()
    return False


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a wrapper that forks instead of exec'ing is this process's parent
    then, and the request ties this process to that one instead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


class Processes:
    """Child processes, each in its own process group, stopped together.

    The groups stay in this process's session: Linux schedules each session as one group
    (autogroup), and the node table's scheduling prefix only ranks processes within a group, so
    a planner in a session of its own would take as much CPU as cloud_filter however idle its
    policy (measured: two busy loops on one core, one under SCHED_IDLE, got 50% each in two
    sessions, 99.7% and 0.3% in one).
    """

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self._errors: dict[str, IO[bytes]] = {}
        self._commands: dict[str, tuple[list[str], bool]] = {}
        self.respawns: dict[str, int] = {}
        self.respawned_at: dict[str, float] = {}  # name -> time.monotonic() of the last respawn

    def start(self, name: str, cmd: list[str], quiet: bool = True) -> subprocess.Popen:
        """Start ``cmd``; a quiet one's log is dropped, but its stderr is kept for ``exited``."""
        if quiet and name not in self._errors:
            self._errors[name] = tempfile.TemporaryFile()
        # stdin: in a background group of the terminal's session, a read would stop the node
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL if quiet else None,
            stderr=self._errors.get(name),
            process_group=0,
            env=child_env(),
        )
        self.procs = [(n, p) for n, p in self.procs if n != name] + [(name, proc)]
        self._commands[name] = (cmd, quiet)
        return proc

    def respawn(self, *ignore: str) -> list[str]:
        """Start again the processes that exited (but those in ``ignore``); their names."""
        dead = [name for name, proc in self.procs if name not in ignore and proc.poll() is not None]
        for name in dead:
            self.start(name, *self._commands[name])
            self.respawns[name] = self.respawns.get(name, 0) + 1
            self.respawned_at[name] = time.monotonic()
        return dead

    def exited(self, *ignore: str) -> dict[str, str]:
        """The processes that have exited (but those in ``ignore``): name -> exit code and the
        end of their stderr."""
        out = {}
        for name, proc in self.procs:
            if name not in ignore and proc.poll() is not None:
                tail = self._stderr_tail(name, 2000)
                out[name] = f"exit code {proc.returncode}" + (f"\n{tail}" if tail else "")
        return out

    def _stderr_tail(self, name: str, chars: int) -> str:
        log = self._errors.get(name)
        if log is None:
            return ""
        log.seek(0)
        return log.read().decode(errors="replace")[-chars:]

    def stop(self, grace: float = 10.0) -> dict[str, int]:
        """SIGINT to every group; those still running after ``grace`` seconds are killed, and
        said so on stderr with the end of theirs (their stacks among it)."""
        for _, proc in self.procs:
            if proc.poll() is None:
                _signal_group(proc, signal.SIGINT)
        deadline = time.monotonic() + grace
        codes = {}
        for name, proc in self.procs:
            if not stop_stuck(proc, max(0.1, deadline - time.monotonic())):
                tail = self._stderr_tail(name, 4000)
                print(f"{name} did not exit within {grace:g} s of SIGINT: killed\n{tail}", file=sys.stderr)
            codes[name] = proc.returncode
        self.procs.clear()
        for log in self._errors.values():
            log.close()
        self._errors.clear()
        return codes


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
