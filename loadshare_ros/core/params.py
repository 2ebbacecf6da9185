"""Parameter metadata shared by every stage's config dataclass.

A stage's config is a frozen dataclass whose fields carry their ROS parameter name, description
and range in ``dataclasses.field(metadata=...)``. The nodes declare parameters from it, so each
default lives in one place (the dataclass) and ``config/loadshare.yaml`` mirrors it (tested).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from loadshare_ros.core.errors import ConfigError


def param(
    default: Any,
    name: str,
    doc: str,
    low: float | None = None,
    high: float | None = None,
    choices: tuple[str, ...] = (),
) -> Any:
    """A dataclass field with its ROS parameter name, description and range.

    Args:
        default: default value (float, int, bool, str or tuple of floats).
        name: dotted ROS parameter name, e.g. ``robot.max_force``.
        doc: one-line description with the unit.
        low, high: inclusive numeric range advertised to ROS tools (None: unbounded).
        choices: allowed values of a string parameter.
    """
    meta = {"name": name, "doc": doc, "low": low, "high": high, "choices": choices}
    if isinstance(default, (list, tuple)):
        return dataclasses.field(default_factory=lambda: tuple(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter of a config dataclass."""

    field: str
    name: str
    doc: str
    default: Any
    low: float | None
    high: float | None
    choices: tuple[str, ...]


def param_specs(config_cls: type) -> list[ParamSpec]:
    """The ROS parameters of a config dataclass, in field order."""
    specs = []
    for f in dataclasses.fields(config_cls):
        if "name" not in f.metadata:
            continue
        factory = f.default_factory
        default = factory() if callable(factory) else f.default
        m = f.metadata
        specs.append(ParamSpec(f.name, m["name"], m["doc"], default, m["low"], m["high"], m["choices"]))
    return specs


def check_ranges(config: Any) -> None:
    """Raise ConfigError naming the first field outside its advertised range or choices."""
    for spec in param_specs(type(config)):
        value = getattr(config, spec.field)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if spec.choices and v not in spec.choices:
                raise ConfigError(f"{spec.name} must be one of {list(spec.choices)}, got {v!r}")
            if isinstance(v, str) or spec.choices:
                continue
            if v != v:  # NaN
                raise ConfigError(f"{spec.name} must be a number, got NaN")
            if spec.low is not None and v < spec.low:
                raise ConfigError(f"{spec.name} must be >= {spec.low}, got {v}")
            if spec.high is not None and v > spec.high:
                raise ConfigError(f"{spec.name} must be <= {spec.high}, got {v}")


def from_params(config_cls: type, values: dict[str, Any]) -> Any:
    """A config dataclass from ROS parameter values by dotted name (a params file's
    ``ros__parameters``); the others keep their defaults. Raises ConfigError on an unknown name."""
    specs = {spec.name: spec for spec in param_specs(config_cls)}
    unknown = sorted(set(values) - set(specs))
    if unknown:
        raise ConfigError(f"unknown {config_cls.__name__} parameters: {', '.join(unknown)}")
    return config_cls(
        **{specs[name].field: tuple(v) if isinstance(v, list) else v for name, v in values.items()}
    )
