"""config/loadshare.yaml mirrors the core's config defaults; setup.py installs every node."""

from __future__ import annotations

import ast
import re
import subprocess

import pytest
import yaml
from conftest import PARAMS_FILE, ROOT

from loadshare_ros.core.params import param_specs
from loadshare_ros.node_table import NODES, config_class


def yaml_sections() -> dict[str, dict]:
    data = yaml.safe_load(PARAMS_FILE.read_text())
    return {key.split("/")[-1]: value["ros__parameters"] for key, value in data.items()}


@pytest.mark.parametrize("entry", NODES, ids=[n.executable for n in NODES])
def test_yaml_values_equal_the_dataclass_defaults(entry):
    section = yaml_sections()[entry.executable]
    specs = param_specs(config_class(entry))
    assert set(section) == {s.name for s in specs}
    for spec in specs:
        value, expected = section[spec.name], spec.default
        if isinstance(expected, tuple):
            value, expected = tuple(value), expected
        assert value == expected, spec.name
        # rclpy refuses a params-file int for a double parameter: 1.0 must be written 1.0
        for v, e in zip(*(x if isinstance(x, tuple) else (x,) for x in (value, expected))):
            assert type(v) is type(e), f"{spec.name}: YAML {v!r} is not a {type(e).__name__}"


def test_every_node_in_the_table_is_a_console_script():
    tree = ast.parse((ROOT / "setup.py").read_text())
    executables = next(
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES"
    )
    names = {k.value for k in executables.keys}
    assert {n.executable for n in NODES} <= names
    for name, target in zip(names, executables.values):
        module = target.value.split(":")[0]
        assert (ROOT / (module.replace(".", "/") + ".py")).exists(), name


# The ROS layer and the deployment layer sit on top of the core, never under it.
NOT_IN_CORE = ("loadshare_ros.nodes", "loadshare_ros.node_table")


def imported_modules(source: str, package: tuple[str, ...]) -> list[str]:
    """The absolute names of the modules that the source's imports name, relative imports
    resolved in ``package``; ``from a import b`` names both a and a.b (b may be a module)."""
    names = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = list(package[: len(package) - node.level + 1]) if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            names += [module] + [f"{module}.{a.name}" for a in node.names]
    return names


def test_imported_modules_resolves_every_form_of_import():
    source = (
        "import loadshare_ros.nodes.common\nfrom loadshare_ros import node_table\n"
        "from ...nodes import conversions\nfrom .. import node_table as table\nfrom . import ik\n"
    )
    names = imported_modules(source, ("loadshare_ros", "core", "arm"))
    assert {
        "loadshare_ros.nodes.common",
        "loadshare_ros.node_table",
        "loadshare_ros.nodes.conversions",
        "loadshare_ros.core.node_table",
        "loadshare_ros.core.arm.ik",
    } <= set(names)


def test_the_core_never_imports_ros_nor_the_nodes():
    for path in (ROOT / "loadshare_ros" / "core").rglob("*.py"):
        package = path.relative_to(ROOT).with_suffix("").parts[:-1]
        for name in imported_modules(path.read_text(), package):
            where = f"{path.relative_to(ROOT)} imports {name}"
            root = name.split(".")[0]
            assert (
                root not in {"rclpy", "rosidl_runtime_py"}
                and not root.endswith("_msgs")
                and root not in {"std_srvs", "builtin_interfaces"}
            ), where
            assert not any(name == m or name.startswith(m + ".") for m in NOT_IN_CORE), where


def test_rviz_layout_shows_the_graphs_topics():
    from loadshare_ros.observer import OUTPUTS

    layout = yaml.safe_load((ROOT / "config" / "loadshare.rviz").read_text())
    topics = {d["Topic"]["Value"] for d in layout["Visualization Manager"]["Displays"] if "Topic" in d}
    published = {f"/loadshare/{t}" for t in OUTPUTS} | {
        "/camera/depth/points",
        "/loadshare/target_cloud",
        "/loadshare/markers",
        "/loadshare/ega_preplanner/markers",
    }
    assert topics <= published, topics - published
    assert {"/loadshare/markers", "/loadshare/selected_grasp", "/loadshare/support_plane"} <= topics


# every parameter documented: test_docs.py (docs/parameters.md, generated from the dataclasses)


def test_the_repository_names_no_path_outside_itself():
    # a user clones the repository alone: nothing it ships may read a sibling folder
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    outside = re.compile(r"\.\./shared|parent / \"shared\"|INTERFACES\.md")
    offenders = [
        name
        for name in tracked
        if (ROOT / name).suffix not in {".pcd", ".mcap", ".png"}
        and (ROOT / name).is_file()
        and outside.search((ROOT / name).read_text(errors="replace"))
    ]
    assert not offenders, offenders
    assert (ROOT / "docs" / "interface.md").is_file()
