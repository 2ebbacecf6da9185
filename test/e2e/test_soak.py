"""The soak benchmark's CI-sized run (issue: reliability you can show): two minutes of lifts
every 20 s through the five node processes at 30 Hz, ``~/reset`` between lifts. Every lift is
decided and no node's own memory (RSS less shared memory) grows after the first minute. The
frames dropped are printed, not bounded: this scene's clouds cost cloud_filter more than
bench_graph's on two cores (docs/limitations.md). The 30-minute run is
``python bench/bench_soak.py``."""

from __future__ import annotations

import subprocess
import sys
import threading

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))

from bench_soak import Usage, growth, own_growth, soak  # noqa: E402

BUSY = "import time\nend = time.monotonic() + 20\nwhile time.monotonic() < end: pass"


def test_two_minutes_of_lifts_every_20_s(rclpy_context):
    windows = soak(minutes=2.0, window=1.0, lift=20.0, seed=515)
    lifts, decided = sum(w["lifts"] for w in windows), sum(w["decided"] for w in windows)
    sent, dropped = sum(w["sent"] for w in windows), sum(w["dropped"] for w in windows)
    print(
        f"lifts decided {decided} of {lifts}, frames dropped {dropped} of {sent}, own memory "
        f"{own_growth(windows):+.1%}, RSS {growth(windows, 'rss_mb'):+.1%}"
    )
    assert lifts >= 6 and decided == lifts, [w["missing"] for w in windows]
    assert own_growth(windows) <= 0.05, memory(windows)


def test_a_backlog_after_the_first_window_is_no_growth(rclpy_context):
    """Two busy loops beside the graph for 20 s, a minute in: cloud_filter falls behind and
    drops frames. Such a backlog fills buffers that stay. The middleware's pools behind the
    queue are cloud_filter's own: the soak fills them before its first window. The pages it
    reads of the camera publisher's shared-memory segment are in its RSS too, but they are the
    publisher's and bounded by the segment's size: the growth that counts is of RSS less shared
    memory. (CI at a75813a failed on RSS: cloud_filter 235 MB in the first window, 253 MB in the
    last, not split.)"""
    busy: list[subprocess.Popen] = []
    timer = threading.Timer(
        60.0, lambda: busy.extend(subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(2))
    )
    timer.start()
    try:
        windows = soak(minutes=2.0, window=0.5, lift=20.0, seed=515)
    finally:
        timer.cancel()
        for proc in busy:
            proc.wait()
    dropped = [w["dropped"] for w in windows]
    assert sum(dropped[1:]) > 0, dropped  # the backlog came after the first window
    assert own_growth(windows) <= 0.05, memory(windows)


def window(*rss: float, shm: float = 80.0) -> dict:
    """The figures of a window whose samples, one every 10 s, found a node at ``rss`` [MB],
    ``shm`` of it shared."""
    samples = [
        Usage(10.0 * i, 300 * i, {"node": r}, {"node": shm}, {}, 0.0, (0, 0)) for i, r in enumerate(rss)
    ]
    return Usage.between(samples)


def test_a_windows_rss_is_the_median_of_its_samples():
    """A sample that lands on a cloud in flight is no growth; memory that stays is."""
    first = window(200, 201, 201, 201)
    assert first["rss_mb"] == {"node": 201} and first["own_mb"] == {"node": 121}
    assert own_growth([first, window(201, 201, 201, 212)]) == 0.0
    assert own_growth([first, window(201, 212, 212, 212)]) > 0.05


def test_shared_memory_that_grows_is_no_own_growth():
    """Pages read of a publisher's segment raise RSS, not the node's own memory."""
    windows = [window(227, 227, 227, shm=84), window(253, 253, 253, shm=110)]
    assert growth(windows, "rss_mb") > 0.05 and own_growth(windows) == 0.0
    assert own_growth([window(227, 227, 227, shm=84), window(253, 253, 253, shm=84)]) > 0.05


def memory(windows: list[dict]) -> list[str]:
    """Each window's RSS, shared and own memory per node [MB], for a failure's message."""
    return [
        " ".join(f"{n} {w['rss_mb'][n]:.0f}/{w['shm_mb'][n]:.0f}/{w['own_mb'][n]:.0f}" for n in w["rss_mb"])
        for w in windows
    ]
