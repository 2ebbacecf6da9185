#!/usr/bin/env python3
"""Write docs/parameters.md from the config dataclasses' parameter metadata.

The file's hand-written header (everything above the ``MARKER`` line) is kept; below it, one
table per node is generated from ``param_specs`` of the node's config class: parameter,
default, range or choices, description.

    python scripts/gen_parameters.py           # rewrite docs/parameters.md
    python scripts/gen_parameters.py --check   # exit 1 when docs/parameters.md is stale
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from loadshare_ros.core.params import ParamSpec, param_specs  # noqa: E402
from loadshare_ros.node_table import NODES  # noqa: E402

OUTPUT = ROOT / "docs" / "parameters.md"
MARKER = "<!-- Generated below by scripts/gen_parameters.py from the config dataclasses: do not edit. -->"
COMMAND = "python scripts/gen_parameters.py"

# The nodes whose parameters are documented: the graph's five (node_table.NODES), then the
# bag player, which is not part of the graph. Each is "module:Class" of its config dataclass.
DOCUMENTED: tuple[tuple[str, str], ...] = (
    *((n.executable, n.config) for n in NODES),
    ("bag_player", "loadshare_ros.core.rosbag:BagPlayerConfig"),
)


def config_cls(target: str) -> type:
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)


def number(value: float | int) -> str:
    """A number as short as it reads exactly: integral floats without the point."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def value_text(value) -> str:
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    if isinstance(value, tuple):
        return "`[" + ", ".join(repr(v) if isinstance(v, float) else str(v) for v in value) + "]`"
    return f"`{value!r}`"


def range_text(spec: ParamSpec) -> str:
    if spec.choices:
        return ", ".join(f"`{c}`" for c in spec.choices)
    if spec.low is not None and spec.high is not None:
        return f"{number(spec.low)} to {number(spec.high)}"
    if spec.low is not None:
        return f">= {number(spec.low)}"
    if spec.high is not None:
        return f"<= {number(spec.high)}"
    return ""


def cell(text: str) -> str:
    return text.replace("|", "\\|")


def generated() -> str:
    """The generated part of docs/parameters.md, the marker line first."""
    lines = [MARKER]
    for executable, target in DOCUMENTED:
        cls = config_cls(target)
        lines += [
            "",
            f"## `{executable}`",
            "",
            f"From `{target}`.",
            "",
            "| parameter | default | range | description |",
            "|---|---|---|---|",
        ]
        for spec in param_specs(cls):
            lines.append(
                f"| `{spec.name}` | {value_text(spec.default)} | {range_text(spec)} | {cell(spec.doc)} |"
            )
    return "\n".join(lines) + "\n"


def header(text: str) -> str:
    """The hand-written part of an existing docs/parameters.md (up to the marker line)."""
    head, found, _ = text.partition(MARKER)
    if not found:
        raise SystemExit(f"{OUTPUT} has no marker line {MARKER!r}: add it below the header")
    return head


def expected(current: str) -> str:
    """The whole file as the generator writes it, given the current file's header."""
    return header(current) + generated()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when the file is stale")
    args = parser.parse_args(argv)
    current = OUTPUT.read_text() if OUTPUT.exists() else f"# Parameters\n\n{MARKER}"
    text = expected(current)
    if args.check:
        if text != current:
            print(f"{OUTPUT.relative_to(ROOT)} is stale: run {COMMAND}", file=sys.stderr)
            return 1
        return 0
    OUTPUT.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
