"""Exception hierarchy.

Every error a user can cause derives from :class:`InputError`; the command line turns any
:class:`CoarseframeError` into one line on stderr and exit code 2, with no traceback.
"""

from __future__ import annotations


class CoarseframeError(Exception):
    """Base class of every error raised on purpose by coarseframe."""


class InputError(CoarseframeError, ValueError):
    """A value given by the user is outside what the component accepts."""


class UnknownComponentError(InputError, LookupError):
    """A component name that no loaded plugin provides."""


class SimulatorError(CoarseframeError, RuntimeError):
    """A timestepper misbehaved (non-finite output, wrong shape, exception in a realization)."""


class ControllabilityError(CoarseframeError):
    """The augmented linear model cannot be steered to the requested poles."""


def check_range(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False,
                hi_open: bool = False) -> None:
    """Raise :class:`InputError` naming ``name`` unless ``value`` lies in the interval."""
    low_ok = value > lo if lo_open else value >= lo
    high_ok = value < hi if hi_open else value <= hi
    if not (low_ok and high_ok):
        left = "(" if lo_open or lo == -float("inf") else "["
        right = ")" if hi_open or hi == float("inf") else "]"
        raise InputError(f"{name} = {value!r} is outside the accepted range {left}{lo}, {hi}{right}")
