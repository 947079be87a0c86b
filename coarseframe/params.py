"""Component parameters: declaring them, parsing ``name=value`` strings, describing them.

Plugins declare parameters as attrs fields made with :func:`bounded`, which carries the
accepted range and a ``doc`` (:func:`component_field` for a parameter that is itself a
component); :meth:`Registry.create <coarseframe.plugins.Registry.create>` builds a component
from user input and turns every mistake (unknown name, wrong type, out of range) into an
:class:`~coarseframe.errors.InputError` that names the parameter and what it accepts;
:func:`describe_parameters` says what each one means (``coarseframe plugins --options``).
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Callable, Iterable
from typing import Any

import attrs
import numpy as np

from coarseframe.errors import InputError, check_range


def parse_value(text: str) -> Any:
    """``"3"`` -> 3, ``"0.5"`` -> 0.5, ``"800x800"`` -> 640000 (a lattice size),
    ``"true"`` -> True; anything else stays a string."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    factors = lowered.split("x")
    if len(factors) > 1 and all(f.strip().isdigit() for f in factors):
        return math.prod(int(f) for f in factors)
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return text


def parse_assignments(items: Iterable[str], flag: str = "--set") -> dict[str, Any]:
    """Parse ``["name=value", ...]`` (the CLI's ``--set`` or ``--option``) into a dict."""
    params: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise InputError(f"{flag} expects name=value, got {item!r}")
        params[name.strip()] = parse_value(value)
    return params


def _to_number(value: Any) -> Any:
    """Convert numeric strings; leave everything else for the validator to judge."""
    return parse_value(value) if isinstance(value, str) else value


def bounded(default: float, lo: float = -math.inf, hi: float = math.inf, *,
              lo_open: bool = False, hi_open: bool = False, integer: bool = False,
              doc: str = "") -> Any:
    """An attrs field for a numeric model parameter restricted to an interval.

    The error for a bad value names the field and the interval, e.g.
    ``gamma = -1 is outside the accepted range [0, inf)``.
    """

    def validate(instance: Any, attribute: attrs.Attribute, value: Any) -> None:
        kind = "an integer" if integer else "a real number"
        is_number = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not is_number or (integer and not float(value).is_integer()):
            raise InputError(f"{attribute.name} must be {kind}, got {value!r}")
        check_range(attribute.name, value, lo, hi, lo_open=lo_open, hi_open=hi_open)

    def convert(value: Any) -> Any:
        value = _to_number(value)
        if integer and isinstance(value, float) and value.is_integer():
            return int(value)
        return value

    return attrs.field(default=default, converter=convert, validator=validate,
                       metadata={"doc": doc, "range": (lo, hi, lo_open, hi_open)})


def to_switch(value: Any) -> Any:
    """``True``/``False``, ``"true"``/``"false"`` (any case) and 1/0 as a bool; anything else
    is left for :func:`check_switch` to refuse (``bool("false")`` would be true)."""
    value = _to_number(value)
    if isinstance(value, np.bool_) or (isinstance(value, numbers.Real)
                                       and not isinstance(value, bool) and value in (0, 1)):
        return bool(value)
    return value


def check_switch(instance: Any, attribute: attrs.Attribute, value: Any) -> None:
    if not isinstance(value, bool):
        raise InputError(f"{attribute.name} must be true or false, got {value!r}")


def switch(default: bool, *, doc: str = "") -> Any:
    """An attrs field for an on/off option (``accepted``: true or false)."""
    return attrs.field(default=default, converter=to_switch, validator=check_switch,
                       metadata={"doc": doc, "accepted": "true or false"})


def accepted_parameters(factory: Any) -> dict[str, inspect.Parameter]:
    """Keyword parameters a factory accepts (the fields of an attrs class)."""
    signature = inspect.signature(factory)
    return {name: prm for name, prm in signature.parameters.items()
            if prm.kind in (prm.POSITIONAL_OR_KEYWORD, prm.KEYWORD_ONLY)}


def component_field(kind: str, factory: Any, *, many: bool = False, doc: str = "",
                    accepted: str = "") -> Any:
    """An attrs field holding another component (``many``: a tuple of them), e.g. the
    designer a continuator uses. :meth:`coarseframe.plugins.Registry.create` turns registry
    names given for it into components (``"a,b"`` or a list of names when ``many``)."""
    return attrs.field(factory=factory, converter=tuple if many else None,
                       metadata={"component": kind, "many": many, "doc": doc,
                                 "accepted": accepted})


@attrs.frozen
class ParameterInfo:
    """What a user needs to set one parameter: its meaning, default and accepted values."""

    name: str
    default: str
    accepted: str
    doc: str


def _accepted(field: attrs.Attribute) -> str:
    """The accepted values: a bounded field's interval, a field's ``metadata["accepted"]``,
    or its type."""
    bounds = field.metadata.get("range")
    if bounds is not None:
        lo, hi, lo_open, hi_open = bounds
        left = "(" if lo_open or math.isinf(lo) else "["
        right = ")" if hi_open or math.isinf(hi) else "]"
        return f"{left}{lo:g}, {hi:g}{right}"
    if "accepted" in field.metadata:
        return str(field.metadata["accepted"])
    annotation = field.type
    return str(annotation if isinstance(annotation, str) else getattr(annotation, "__name__",
                                                                        annotation))


def describe_parameters(factory: Any,
                        name_of: Callable[[str, Any], str | None] | None = None
                        ) -> list[ParameterInfo]:
    """The parameters a component factory accepts, from its attrs fields (the ``doc`` and
    ``range`` that :func:`bounded` records, or a field's ``metadata["doc"]``).

    :param name_of: (kind, component) -> its registry name, to show a component-valued
        default by name rather than by its repr.
    """
    if not attrs.has(factory):
        return [ParameterInfo(name, "required" if prm.default is prm.empty else repr(prm.default),
                              "", "") for name, prm in accepted_parameters(factory).items()]
    infos = []
    for field in attrs.fields(factory):
        if not field.init:
            continue
        default = field.default
        if isinstance(default, attrs.Factory):  # type: ignore[arg-type]
            default = default.factory()
        kind = field.metadata.get("component")
        if kind is not None and name_of is not None and default is not None:
            named = [name_of(kind, d) or repr(d) for d in
                     (default if field.metadata.get("many") else (default,))]
            default = tuple(named) if field.metadata.get("many") else named[0]
        infos.append(ParameterInfo(field.alias or field.name,
                                   "required" if default is attrs.NOTHING else repr(default),
                                   _accepted(field), field.metadata.get("doc", "")))
    return infos
