"""The graph's child processes: one that does not exit on SIGINT is killed and shows where it hung."""

import signal
import sys
import time

from loadshare_ros.processes import Processes

CHILD = """
import signal, sys, time
from loadshare_ros.processes import stacks_on_request
stacks_on_request()
signal.signal(signal.SIGINT, {handler})
def stuck_in_clean_up():
    sys.stderr.write("ready\\n"); sys.stderr.flush()
    time.sleep(60)
stuck_in_clean_up()
"""


def _start(procs: Processes, name: str, handler: str) -> None:
    procs.start(name, [sys.executable, "-c", CHILD.format(handler=handler)])
    deadline = time.monotonic() + 10.0
    while "ready" not in procs._stderr_tail(name, 100):
        assert time.monotonic() < deadline, f"{name} never started"
        time.sleep(0.05)


def test_a_child_that_ignores_sigint_is_killed_after_printing_its_stacks(capsys):
    procs = Processes()
    _start(procs, "hung", "signal.SIG_IGN")
    _start(procs, "polite", "signal.default_int_handler")
    start = time.monotonic()
    codes = procs.stop(grace=0.5)
    assert time.monotonic() - start < 5.0
    assert codes["hung"] == -signal.SIGKILL
    assert codes["polite"] == -signal.SIGINT  # ended by its KeyboardInterrupt, not killed
    err = capsys.readouterr().err
    assert "hung did not exit within 0.5 s of SIGINT: killed" in err
    assert "stuck_in_clean_up" in err.split("hung did not exit")[1]  # its stack, from its stderr
    assert "polite did not exit" not in err


def test_a_stuck_child_outside_a_group_of_its_own_is_killed_alone():
    """demo.py's and the tests' single nodes do not lead a process group: a group kill finds no
    group of theirs, and the stop waited for ever."""
    import subprocess
    import threading

    from loadshare_ros.processes import stop_stuck

    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD.format(handler="signal.SIG_IGN")], stderr=subprocess.PIPE, text=True
    )
    assert proc.stderr.readline() == "ready\n"
    proc.send_signal(signal.SIGINT)
    done: list[bool] = []
    stopper = threading.Thread(target=lambda: done.append(stop_stuck(proc, 0.5)), daemon=True)
    stopper.start()
    stopper.join(10.0)
    if not done:  # left running: do not leave it behind
        proc.kill()
    assert done == [False]
    assert proc.returncode == -signal.SIGKILL
    assert "stuck_in_clean_up" in proc.stderr.read()
