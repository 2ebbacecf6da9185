"""An exception the node does not expect (a fault of the code, not bad input) is reported as a
bug, with its traceback in the log and an ERROR diagnostic, and the node stays up. Bad input is
a LoadshareError; a plain ValueError from numpy is a bug like any other (before the error root,
the nodes caught every ValueError and reported it as bad input)."""

from __future__ import annotations

import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from test_qp_postplanner import HUMAN, Inputs, Outputs, candidates

import loadshare_ros.nodes.qp_postplanner as qp


@pytest.mark.parametrize(
    "slip", [IndexError("index 3 is out of bounds"), ValueError("operands could not be broadcast together")]
)
def test_an_unexpected_exception_is_a_bug_report_and_the_next_input_is_ranked(ros_node, monkeypatch, slip):
    real, calls = qp.rank_about, []

    def faulty(*args):
        calls.append(args)
        if len(calls) == 1:
            raise slip  # what a core's slip looks like
        return real(*args)

    monkeypatch.setattr(qp, "rank_about", faulty)
    node = qp.QpPostPlanner()  # in this process, so that its core can be made to fail
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.add_node(ros_node)

    def spin_until(predicate, timeout=20.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    try:
        inputs, out = Inputs(ros_node), Outputs(ros_node)
        assert spin_until(lambda: inputs.cands.get_subscription_count() > 0)
        cand_pos, cand_quat = candidates()
        inputs.publish_all(cand_pos, cand_quat)
        name = type(slip).__name__
        assert spin_until(lambda: any("bug while handling" in e and name in e for e in out.errors()))
        assert not out.ranked
        inputs.point(inputs.human, HUMAN + [0.0, 0.0, 0.02])  # the next input: 2 cm away, replans
        assert spin_until(lambda: out.ranked)
        assert len(calls) >= 2
    finally:
        executor.remove_node(node)
        node.destroy_node()
