"""The documentation: docs/parameters.md as scripts/gen_parameters.py writes it from the config
dataclasses, a changelog and a licence."""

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
    assert current == generator().expected(current), \
        f"docs/parameters.md is stale: run `{REGENERATE}` (after `source scripts/env.sh`)"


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


def test_changelog_and_licence():
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in changelog
    assert re.search(r"^## \[\d+\.\d+\.\d+\] - \d{4}-\d{2}-\d{2}$", changelog, flags=re.M)
    assert set(re.findall(r"^### (\w+)", changelog, flags=re.M)) <= {
        "Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"}
    licence = (ROOT / "LICENSE").read_text()
    assert "BSD 3-Clause License" in licence and "The loadshare_ros authors" in licence
    assert "<license>BSD-3-Clause</license>" in (ROOT / "package.xml").read_text()
