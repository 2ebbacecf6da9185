"""bench/bench_fuzz.py at CI size: malformed messages of every kind into every input of the five
nodes at 30 Hz each, valid probes among them that must be answered as the core answers them,
random parameter changes (valid and invalid) whose outcome the config dataclasses predict; no
node may crash, report a bug or publish garbage. A run this short ends before the allocators'
high-water marks (the benchmark's RSS growth below 5% is measured over 2,000 messages per node):
here the RSS may only not run away."""

from __future__ import annotations

import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
import bench_fuzz  # noqa: E402

MESSAGES = 200  # malformed messages per node (the benchmark sends 2,000)
RSS_LIMIT = 0.5  # growth after the warm-up


def test_malformed_messages_at_rate_crash_no_node_and_the_valid_ones_are_answered(rclpy_context):
    settings = bench_fuzz.Settings(messages=MESSAGES, burst=50)
    fuzz = bench_fuzz.Fuzz(bench_fuzz.Scenario.load(), settings)
    stats = fuzz.run()
    print(bench_fuzz.report(stats, settings, fuzz.seconds, RSS_LIMIT))
    assert set(stats) == {n.executable for n in bench_fuzz.NODES}
    assert sum(sum(st.sent.values()) for st in stats.values()) >= 5 * MESSAGES
    assert all(st.probes >= MESSAGES // settings.burst for st in stats.values())
    assert all(st.params["accepted"] and st.params["rejected"] for st in stats.values())
    assert not bench_fuzz.failures(stats, RSS_LIMIT)
