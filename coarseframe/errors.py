"""Exception hierarchy.

Every error a user can cause derives from :class:`InputError`; the command line turns any
:class:`CoarseframeError` into one line on stderr and exit code 2, with no traceback.
"""

from __future__ import annotations

import math


class CoarseframeError(Exception):
    """Base class of every error raised on purpose by coarseframe."""


class InputError(CoarseframeError, ValueError):
    """A value given by the user is outside what the component accepts."""


class UnknownComponentError(InputError, LookupError):
    """A component name that no loaded plugin provides."""


class SimulatorError(CoarseframeError, RuntimeError):
    """A timestepper misbehaved (non-finite output, wrong shape, exception in a realization)."""


class LeftBounds(SimulatorError):
    """A simulation returned a coarse state beyond the model's declared ``coarse_bounds``:
    where that persists, the branch runs out of the box the model is defined on."""


class PluginError(CoarseframeError):
    """A plugin's own code failed outside a simulation (building a component, say); the
    message names the plugin and its distribution."""


class ControllabilityError(CoarseframeError):
    """The augmented linear model cannot be steered to the requested poles."""


def describe_failure(exc: BaseException) -> str:
    """``TypeError: ...``, or what a ``sys.exit`` inside a plugin amounts to."""
    if isinstance(exc, SystemExit):
        return f"SystemExit: the plugin called sys.exit({exc.code!r})"
    return f"{type(exc).__name__}: {exc}"


def format_range(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> str:
    """``[0.0, 1.0]``, ``(0.0, inf)``: the interval as the error messages print it."""
    left = "(" if lo_open or lo == -math.inf else "["
    right = ")" if hi_open or hi == math.inf else "]"
    return f"{left}{lo}, {hi}{right}"


def check_range(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False,
                hi_open: bool = False) -> None:
    """Raise :class:`InputError` naming ``name`` unless ``value`` is a finite number in the
    interval (an infinite bound means "no limit", never that infinity itself is accepted)."""
    interval = format_range(lo, hi, lo_open=lo_open, hi_open=hi_open)
    if not math.isfinite(value):
        raise InputError(f"{name} = {value!r} is not a finite number (accepted range {interval})")
    low_ok = value > lo if lo_open else value >= lo
    high_ok = value < hi if hi_open else value <= hi
    if not (low_ok and high_ok):
        raise InputError(f"{name} = {value!r} is outside the accepted range {interval}")
