"""The README's interface table against the running graph: every topic a node publishes or
subscribes, its type and its QoS, as the five node processes report them over DDS."""

from __future__ import annotations

import re

from conftest import ROOT, spin_until
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from loadshare_ros.node_table import NAMESPACE, NODES

OURS = [n.executable for n in NODES]
PLANNERS = ["ega_preplanner", "qp_postplanner", "arm_executor"]
IGNORED = {"/rosout", "/parameter_events"}


def readme_rows() -> list[dict]:
    """The rows of the README's topic table: topics (resolved), type, QoS text, from, to."""
    lines = (ROOT / "README.md").read_text().splitlines()
    start = lines.index("| topic | type | QoS | from → to |") + 2
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        topic, kind, qos, route = (c.strip() for c in line.strip("|").split(" | "))
        source, _, sinks = route.partition("→")
        names = [t if t.startswith("/") else f"{NAMESPACE}/{t}" for t in re.findall(r"`([^`]+)`", topic)]
        sinks = set(re.findall(r"\w+", sinks)) | (set(PLANNERS) if "all planners" in sinks else set())
        rows.append(
            {
                "topics": names,
                "type": re.match(r"\w+/\w+", kind).group(0).replace("/", "/msg/"),
                "qos": qos,
                "from": source.strip(),
                "to": sinks & set(OURS),
            }
        )
    return rows


def test_the_readme_table_is_what_the_nodes_publish_and_subscribe(start_node, ros_node):
    for name in OURS:
        start_node(name)

    def graph(kind: str) -> dict[str, dict[str, str]]:
        lookup = getattr(ros_node, f"get_{kind}_names_and_types_by_node")
        return {n: {t: types[0] for t, types in lookup(n, NAMESPACE) if t not in IGNORED} for n in OURS}

    def up() -> bool:
        names = {n for n, ns in ros_node.get_node_names_and_namespaces() if ns == NAMESPACE}
        return set(OURS) <= names and all(graph("publisher").values())

    assert spin_until(ros_node, up, 60)
    spin_until(ros_node, lambda: False, 2.0)  # every endpoint discovered
    published, subscribed = graph("publisher"), graph("subscriber")
    rows = readme_rows()
    documented: dict[str, set[str]] = {n: set() for n in OURS}
    for row in rows:
        for topic in row["topics"]:
            if row["from"] in OURS:
                node = row["from"]
                assert published[node].get(topic) == row["type"], (node, topic, published[node])
                documented[node].add(topic)
                info = next(i for i in ros_node.get_publishers_info_by_topic(topic) if i.node_name == node)
                reliable = info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                latched = info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                if row["qos"].startswith("reliable, transient local"):
                    assert reliable and latched, (topic, info.qos_profile)
                elif row["qos"].startswith("sensor data"):
                    assert not reliable and not latched, (topic, info.qos_profile)
            for node in row["to"]:
                assert subscribed[node].get(topic) == row["type"], (node, topic, subscribed[node])
    for node in OURS:  # nothing published that the table does not name (diagnostics: every node)
        extra = set(published[node]) - documented[node] - {"/diagnostics"}
        assert not extra, f"{node} publishes {extra}, not in the README's table"
