"""The soak benchmark's CI-sized run (issue: reliability you can show): two minutes of lifts
every 20 s through the five node processes at 30 Hz, ``~/reset`` between lifts. Every lift is
decided and no node's memory grows after the first minute. The frames dropped are printed, not
bounded: this scene's clouds cost cloud_filter more than bench_graph's on two cores
(docs/limitations.md). The 30-minute run is ``python bench/bench_soak.py``."""

from __future__ import annotations

import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))

from bench_soak import Usage, rss_growth, soak  # noqa: E402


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


def test_a_windows_rss_is_the_median_of_its_samples():
    """A sample that lands on a cloud in flight is no growth; memory that stays is."""

    def window(*rss: float) -> dict:
        samples = [Usage(10.0 * i, 300 * i, {"node": r}, {}, 0.0, (0, 0)) for i, r in enumerate(rss)]
        return Usage.between(samples)

    first = window(200, 201, 201, 201)
    assert first["rss_mb"] == {"node": 201}
    assert rss_growth([first, window(201, 201, 201, 212)]) == 0.0
    assert rss_growth([first, window(201, 212, 212, 212)]) > 0.05
