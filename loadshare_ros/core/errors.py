"""The error root of every stage.

A stage raises a ``LoadshareError`` subclass for input it cannot use (a cloud without a target, a
pose with a zero quaternion, a parameter out of range): the nodes turn those into diagnostics.
Anything else that escapes a stage is a fault of the code, reported as a bug with its traceback.
``LoadshareError`` is a ``ValueError``, so callers that caught ValueError before still do.
"""

from __future__ import annotations


class LoadshareError(ValueError):
    """Input a stage cannot use."""


class ConfigError(LoadshareError):
    """A parameter value (or combination) a stage cannot run with."""


class FrameError(LoadshareError):
    """A pose, rotation or transform that is not one (zero quaternion, non-finite, a TF loop)."""
