"""The documentation: a README of at most 12 KB, docs/parameters.md as scripts/gen_parameters.py
writes it from the config dataclasses, every relative link of README.md and docs/*.md reaching a
file, a changelog and a licence."""

from __future__ import annotations

import importlib.util
import re

import pytest
from conftest import ROOT

from loadshare_ros.core.params import param_specs
from loadshare_ros.node_table import NODES, config_class

PARAMETERS = ROOT / "docs" / "parameters.md"
REGENERATE = "python scripts/gen_parameters.py"


def generator():
    spec = importlib.util.spec_from_file_location("gen_parameters", ROOT / "scripts" / "gen_parameters.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_parameters_md_is_what_the_generator_writes():
    current = PARAMETERS.read_text()
    assert current == generator().expected(current), (
        f"docs/parameters.md is stale: run `{REGENERATE}` (after `source scripts/env.sh`)"
    )


def test_the_generators_check_flags_a_stale_file(tmp_path, monkeypatch):
    gen = generator()
    stale = tmp_path / "parameters.md"
    stale.write_text(PARAMETERS.read_text().replace("| `epsilon` |", "| `epsilon_old` |"))
    monkeypatch.setattr(gen, "OUTPUT", stale)
    monkeypatch.setattr(gen, "ROOT", tmp_path)
    assert gen.main(["--check"]) == 1
    assert gen.main([]) == 0
    assert gen.main(["--check"]) == 0
    assert stale.read_text() == gen.expected(PARAMETERS.read_text())


@pytest.mark.parametrize("entry", NODES, ids=[n.executable for n in NODES])
def test_parameters_md_documents_every_parameter(entry):
    text = PARAMETERS.read_text()
    section = text.split(f"\n## `{entry.executable}`\n", 1)[-1].split("\n## ", 1)[0]
    assert section != text, f"docs/parameters.md has no section for {entry.executable}"
    missing = [s.name for s in param_specs(config_class(entry)) if f"| `{s.name}` |" not in section]
    assert not missing, f"docs/parameters.md lacks the parameters {missing} of {entry.executable}"


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path) -> set[str]:
    return {
        slug(line.lstrip("#")) for line in without_code(path.read_text()).splitlines() if line.startswith("#")
    }


def without_code(text: str) -> str:
    return re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)


def documents() -> list:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("path", documents(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_reaches_a_file(path):
    text = without_code(path.read_text())
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        resolved = (path.parent / file).resolve() if file else path
        if not resolved.exists() or ROOT.resolve() not in (resolved, *resolved.parents):
            broken.append(target)
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(target)
    assert not broken, f"{path.relative_to(ROOT)} links to what does not exist: {broken}"


def test_the_readme_is_at_most_12_kb_and_starts_with_the_two_commands():
    readme = (ROOT / "README.md").read_bytes()
    assert len(readme) <= 12 * 1024, f"README.md is {len(readme)} bytes: move detail into docs/"
    first = readme.decode().splitlines()[:5]
    assert first[3].startswith("./scripts/run_demo.sh "), first
    assert first[4].startswith("./scripts/run_tests.sh "), first


def test_changelog_and_licence():
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in changelog
    assert re.search(r"^## \[\d+\.\d+\.\d+\] - \d{4}-\d{2}-\d{2}$", changelog, flags=re.M)
    assert set(re.findall(r"^### (\w+)", changelog, flags=re.M)) <= {
        "Added",
        "Changed",
        "Deprecated",
        "Removed",
        "Fixed",
        "Security",
    }
    licence = (ROOT / "LICENSE").read_text()
    assert "BSD 3-Clause License" in licence and "The loadshare_ros authors" in licence
    assert "<license>BSD-3-Clause</license>" in (ROOT / "package.xml").read_text()
