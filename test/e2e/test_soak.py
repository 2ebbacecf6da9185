"""The soak benchmark's CI-sized run (issue: reliability you can show): two minutes of lifts
every 20 s through the five node processes at 30 Hz, ``~/reset`` between lifts. Every lift is
decided and no node's memory grows after the first minute. The frames dropped are printed, not
bounded: this scene's clouds cost cloud_filter more than bench_graph's on two cores
(docs/limitations.md). The 30-minute run is ``python bench/bench_soak.py``."""

from __future__ import annotations

import subprocess
import sys
import threading

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))

from bench_soak import Usage, rss_growth, soak  # noqa: E402

BUSY = "import time\nend = time.monotonic() + 20\nwhile time.monotonic() < end: pass"


def test_two_minutes_of_lifts_every_20_s(rclpy_context):
    windows = soak(minutes=2.0, window=1.0, lift=20.0, seed=515)
    lifts, decided = sum(w["lifts"] for w in windows), sum(w["decided"] for w in windows)
    sent, dropped = sum(w["sent"] for w in windows), sum(w["dropped"] for w in windows)
    print(
        f"lifts decided {decided} of {lifts}, frames dropped {dropped} of {sent}, RSS growth "
        f"{rss_growth(windows):+.1%}"
    )
    assert lifts >= 6 and decided == lifts, [w["missing"] for w in windows]
    assert rss_growth(windows) <= 0.05, [w["rss_mb"] for w in windows]


def test_a_backlog_after_the_first_window_is_no_growth(rclpy_context):
    """Two busy loops beside the graph for 20 s, a minute in: cloud_filter falls behind and
    drops frames. Such a backlog fills buffers that stay (shared-memory sample buffers, pools
    behind the queue): it raised cloud_filter's RSS by 38 MB for good, the soak's 2-minute CI
    run failed on it (+5.0% and +7.5%), and the soak now fills them before its first window."""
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
    assert rss_growth(windows) <= 0.05, [w["rss_mb"] for w in windows]


def test_a_windows_rss_is_the_median_of_its_samples():
    """A sample that lands on a cloud in flight is no growth; memory that stays is."""

    def window(*rss: float) -> dict:
        samples = [Usage(10.0 * i, 300 * i, {"node": r}, {}, 0.0, (0, 0)) for i, r in enumerate(rss)]
        return Usage.between(samples)

    first = window(200, 201, 201, 201)
    assert first["rss_mb"] == {"node": 201}
    assert rss_growth([first, window(201, 201, 201, 212)]) == 0.0
    assert rss_growth([first, window(201, 212, 212, 212)]) > 0.05
