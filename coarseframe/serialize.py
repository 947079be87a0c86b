"""JSON codec for run records, so a log read back gives objects equal to the live ones.

Plain JSON loses what the records need: NaN and infinities, array shapes and dtypes, the
difference between tuples and lists, and which class an object was. The encoding keeps them
with a few tagged objects and otherwise stays readable JSON (a viewer such as Foxglove plots
``mean.data[0]`` directly):

==========================  ===========================================================
Python value                JSON
==========================  ===========================================================
None, bool, int, str        themselves
float                       a number; NaN, inf, -inf as ``{"__float__": "NaN"}`` etc.
complex                     ``{"__complex__": [re, im]}``
tuple                       an array (records are immutable, so tuples are the norm)
list                        ``{"__list__": [...]}``
dict                        an object if every key is a string and none is a tag below,
                            else ``{"__dict__": [[key, value], ...]}``
numpy array                 ``{"__ndarray__": dtype, "shape": [...], "data": [...]}``,
                            data flat in C order; complex arrays carry ``real`` and
                            ``imag`` instead of ``data``
numpy scalar                ``{"__scalar__": dtype, "data": [value]}`` (or real/imag)
attrs instance              ``{"__type__": "module:QualName", field: value, ...}``
Enum member                 ``{"__enum__": "module:QualName", "name": member name}``
==========================  ===========================================================

Non-finite array elements are the strings ``"NaN"``, ``"Infinity"`` and ``"-Infinity"``.
Decoding rebuilds attrs objects through their constructors (``init`` fields only), so their
converters and validators run as for a live object; converters must therefore be idempotent.

A log names classes, and decoding imports them: only modules under an allowed prefix are ever
imported, so a log cannot run arbitrary code. Allowed are ``coarseframe``, the top-level
packages of the plugins installed in the ``coarseframe`` entry-point group, and whatever
:func:`allow_module` adds.
"""

from __future__ import annotations

import enum
import functools
import importlib
import json
import math
import re
import types
import typing
from collections.abc import Callable
from importlib import metadata
from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.errors import InputError
from coarseframe.hookspecs import ENTRY_POINT_GROUP, PROJECT_NAME

JSON_SCHEMA_DRAFT = "https://json-schema.org/draft/2020-12/schema"

TYPE_KEY = "__type__"
_ENUM_KEY = "__enum__"
_ARRAY_KEY = "__ndarray__"
_SCALAR_KEY = "__scalar__"
_FLOAT_KEY = "__float__"
_COMPLEX_KEY = "__complex__"
_LIST_KEY = "__list__"
_DICT_KEY = "__dict__"
_TAGS = (TYPE_KEY, _ENUM_KEY, _ARRAY_KEY, _SCALAR_KEY, _FLOAT_KEY, _COMPLEX_KEY, _LIST_KEY,
         _DICT_KEY)

_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}
_DTYPES = frozenset({"bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32",
                     "uint64", "float16", "float32", "float64", "complex64", "complex128"})

_allowed: set[str] = {PROJECT_NAME}
_classes: dict[str, type] = {}


class DecodeError(InputError):
    """Data that is not a valid encoding of run records (or names a class that is not allowed)."""


# -- the allow-list of modules whose classes a log may name -----------------------------------
def allow_module(prefix: str) -> None:
    """Let logs name classes from module ``prefix`` and its submodules (a plugin, a test)."""
    if not all(part.isidentifier() for part in prefix.split(".")):
        raise InputError(f"module prefix {prefix!r} is not a dotted module name")
    _allowed.add(prefix)


@functools.cache
def _plugin_packages() -> frozenset[str]:
    """Top-level packages of the installed plugins, read from metadata without importing them."""
    return frozenset(ep.module.partition(".")[0]
                     for ep in metadata.entry_points(group=ENTRY_POINT_GROUP))


def allowed_modules() -> frozenset[str]:
    """Module prefixes whose classes decoding may import."""
    return frozenset(_allowed) | _plugin_packages()


def _is_allowed(module: str) -> bool:
    return any(module == prefix or module.startswith(prefix + ".") for prefix in allowed_modules())


def type_tag(cls: type) -> str:
    """``"module:QualName"``, the name under which a class is written to a log."""
    if "<locals>" in cls.__qualname__:
        raise TypeError(f"cannot serialize instances of {cls.__qualname__}: a class defined "
                        "inside a function cannot be found again when the log is read")
    return f"{cls.__module__}:{cls.__qualname__}"


def _resolve(tag: Any, kind: str) -> type:
    """The attrs class (``kind="attrs"``) or Enum (``kind="enum"``) a tag names, if allowed."""
    key = f"{kind}/{tag}"
    if key in _classes:
        return _classes[key]
    module_name, sep, qualname = tag.partition(":") if isinstance(tag, str) else ("", "", "")
    if not (sep and qualname and all(p.isidentifier() for p in module_name.split("."))):
        raise DecodeError(f"malformed type tag {tag!r}; expected 'module:QualName'")
    if not _is_allowed(module_name):
        raise DecodeError(
            f"type {tag!r} is not from an allowed module ({', '.join(sorted(allowed_modules()))});"
            " register a plugin module with coarseframe.serialize.allow_module()")
    try:
        found: Any = importlib.import_module(module_name)
    except Exception as exc:  # a missing module, or one that fails while importing
        raise DecodeError(f"type {tag!r}: cannot import module {module_name!r} "
                          f"({type(exc).__name__}: {exc})") from None
    for part in qualname.split("."):
        found = getattr(found, part, None)
    is_class = isinstance(found, type)
    if kind == "attrs" and not (is_class and attrs.has(found)):
        raise DecodeError(f"type {tag!r} does not name an attrs class in this version of "
                          f"{module_name}")
    if kind == "enum" and not (is_class and issubclass(found, enum.Enum)):
        raise DecodeError(f"type {tag!r} does not name an Enum in this version of {module_name}")
    _classes[key] = found
    return found


# -- encoding ---------------------------------------------------------------------------------
def to_jsonable(obj: Any) -> Any:
    """``obj`` as JSON-compatible data (no NaN anywhere); inverse of :func:`from_jsonable`.

    :raises TypeError: for a value of a type the codec does not know, naming where it sits.
    """
    return _encode(obj, "record")


def _float(value: float) -> Any:
    """A finite float as itself, a non-finite one as its JavaScript spelling."""
    if math.isfinite(value):
        return value
    return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")


def _float_list(values: NDArray[Any]) -> list[Any]:
    floats = values.astype(np.float64).tolist()
    if np.isfinite(values).all():
        return floats
    return [_float(v) for v in floats]


def _payload(array: NDArray[Any], where: str) -> dict[str, Any]:
    """The element data of an array: ``data`` or, for complex dtypes, ``real`` and ``imag``."""
    if array.dtype.name not in _DTYPES:
        raise TypeError(f"cannot serialize a numpy array of dtype {array.dtype} at {where}; "
                        f"supported dtypes: {', '.join(sorted(_DTYPES))}")
    flat = array.reshape(-1)
    kind = array.dtype.kind
    if kind == "c":
        return {"real": _float_list(flat.real), "imag": _float_list(flat.imag)}
    if kind == "f":
        return {"data": _float_list(flat)}
    return {"data": flat.tolist()}


def _encode(obj: Any, where: str) -> Any:
    if isinstance(obj, enum.Enum):  # before str and int: StrEnum and IntEnum members
        return {_ENUM_KEY: type_tag(type(obj)), "name": obj.name}
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.ndarray):
        return {_ARRAY_KEY: obj.dtype.name, "shape": list(obj.shape), **_payload(obj, where)}
    if isinstance(obj, np.generic):
        return {_SCALAR_KEY: obj.dtype.name, **_payload(np.asarray(obj), where)}
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        value = float(obj)
        return value if math.isfinite(value) else {_FLOAT_KEY: _float(value)}
    if isinstance(obj, complex):
        return {_COMPLEX_KEY: [_float(obj.real), _float(obj.imag)]}
    if attrs.has(type(obj)):
        encoded = {TYPE_KEY: type_tag(type(obj))}
        for field in attrs.fields(type(obj)):
            if field.init:
                encoded[field.name] = _encode(getattr(obj, field.name), f"{where}.{field.name}")
        return encoded
    if isinstance(obj, tuple):
        return [_encode(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, list):
        return {_LIST_KEY: [_encode(v, f"{where}[{i}]") for i, v in enumerate(obj)]}
    if isinstance(obj, dict):
        if all(isinstance(k, str) and k not in _TAGS for k in obj):
            return {k: _encode(v, f"{where}[{k!r}]") for k, v in obj.items()}
        return {_DICT_KEY: [[_encode(k, f"{where} key"), _encode(v, f"{where}[{k!r}]")]
                            for k, v in obj.items()]}
    raise TypeError(f"cannot serialize {type(obj).__module__}.{type(obj).__qualname__} at "
                    f"{where}; supported: None, bool, int, float, complex, str, tuple, list, dict,"
                    " numpy arrays and scalars, Enum members and attrs instances")


def dumps(obj: Any) -> bytes:
    """``obj`` as strict UTF-8 JSON (what the log stores per message)."""
    return json.dumps(to_jsonable(obj), allow_nan=False, ensure_ascii=False,
                      separators=(",", ":")).encode("utf-8")


# -- decoding ---------------------------------------------------------------------------------
def from_jsonable(data: Any) -> Any:
    """Rebuild the object :func:`to_jsonable` encoded.

    :raises DecodeError: for malformed data, or a class that is not allowed or no longer exists.
    """
    return _decode(data, "record")


def _expect_keys(data: dict[str, Any], keys: set[str], where: str) -> None:
    if set(data) != keys:
        raise DecodeError(f"{where}: expected the keys {sorted(keys)}, got {sorted(data)}")


_PLAIN = {"f": {float, int}, "c": {float, int}, "b": {bool}, "i": {int}, "u": {int}}
"""Per dtype kind, the JSON element types that need no check one by one."""


def _element(value: Any, kind: str, where: str) -> Any:
    """One array element from JSON, checked against the dtype kind."""
    if kind in "fc":
        if isinstance(value, str) and value in _NONFINITE:
            return _NONFINITE[value]
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif kind == "b":
        if isinstance(value, bool):
            return value
    elif isinstance(value, int) and not isinstance(value, bool):
        return value
    raise DecodeError(f"{where}: {value!r} is not a valid element of a {kind!r}-kind array")


def _elements(data: dict[str, Any], dtype: np.dtype[Any], where: str) -> NDArray[Any]:
    """The flat array held in ``data`` (``data``, or ``real`` and ``imag`` for complex)."""
    names = ("real", "imag") if dtype.kind == "c" else ("data",)
    columns = []
    for name in names:
        values = data.get(name)
        if not isinstance(values, list):
            raise DecodeError(f"{where}: {name!r} must be a list of numbers")
        if set(map(type, values)) <= _PLAIN[dtype.kind]:  # the common case, converted in C
            columns.append(values)
            continue
        columns.append([_element(v, dtype.kind, where) for v in values])
    if len({len(c) for c in columns}) != 1:
        raise DecodeError(f"{where}: 'real' and 'imag' differ in length")
    flat = np.empty(len(columns[0]), dtype=dtype)
    try:
        if dtype.kind == "c":
            flat.real, flat.imag = columns
        else:
            flat[:] = columns[0]
    except (OverflowError, ValueError) as exc:
        raise DecodeError(f"{where}: values do not fit dtype {dtype}: {exc}") from None
    return flat


def _dtype(name: Any, where: str) -> np.dtype[Any]:
    if name not in _DTYPES:
        raise DecodeError(f"{where}: unsupported dtype {name!r}")
    return np.dtype(name)


def _decode_array(data: dict[str, Any], where: str) -> NDArray[Any]:
    dtype = _dtype(data[_ARRAY_KEY], where)
    _expect_keys(data, {_ARRAY_KEY, "shape", *(("real", "imag") if dtype.kind == "c"
                                               else ("data",))}, where)
    shape = data["shape"]
    if not (isinstance(shape, list) and all(type(n) is int and n >= 0 for n in shape)):
        raise DecodeError(f"{where}: shape must be a list of non-negative integers, got {shape!r}")
    flat = _elements(data, dtype, where)
    if flat.size != math.prod(shape):
        raise DecodeError(f"{where}: {flat.size} values do not fill shape {tuple(shape)}")
    try:
        return flat.reshape(shape)
    except ValueError as exc:  # e.g. more dimensions than numpy allows, or one beyond intp
        raise DecodeError(f"{where}: shape {tuple(shape)!r:.80} is not a numpy shape: "
                          f"{exc}") from None


def _decode_scalar(data: dict[str, Any], where: str) -> np.generic:
    dtype = _dtype(data[_SCALAR_KEY], where)
    _expect_keys(data, {_SCALAR_KEY, *(("real", "imag") if dtype.kind == "c" else ("data",))},
                 where)
    flat = _elements(data, dtype, where)
    if flat.size != 1:
        raise DecodeError(f"{where}: a scalar needs exactly one value, got {flat.size}")
    return flat[0]


def _decode_float(value: Any, where: str) -> float:
    if isinstance(value, str) and value in _NONFINITE:
        return _NONFINITE[value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    raise DecodeError(f"{where}: {value!r} is not a float")


def _decode_attrs(data: dict[str, Any], where: str) -> Any:
    cls = _resolve(data[TYPE_KEY], "attrs")
    fields = {f.name: f for f in attrs.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields) - {TYPE_KEY})
    if unknown:
        raise DecodeError(f"{where}: {data[TYPE_KEY]} has no field(s) {', '.join(unknown)} in "
                          "this version of its module")
    kwargs = {fields[name].alias: _decode(value, f"{where}.{name}")
              for name, value in data.items() if name != TYPE_KEY}
    try:
        return cls(**kwargs)
    except Exception as exc:  # the class refuses the data: report it as bad data, not a crash
        raise DecodeError(f"{where}: cannot rebuild {data[TYPE_KEY]}: "
                          f"{type(exc).__name__}: {exc}") from None


def _decode_tagged(data: dict[str, Any], tag: str, where: str) -> Any:
    if tag == TYPE_KEY:
        return _decode_attrs(data, where)
    if tag == _ARRAY_KEY:
        return _decode_array(data, where)
    if tag == _SCALAR_KEY:
        return _decode_scalar(data, where)
    if tag == _ENUM_KEY:
        _expect_keys(data, {_ENUM_KEY, "name"}, where)
        cls = _resolve(data[_ENUM_KEY], "enum")
        try:
            return cls[data["name"]]
        except (KeyError, TypeError):
            raise DecodeError(f"{where}: {data[_ENUM_KEY]} has no member "
                              f"{data['name']!r}") from None
    _expect_keys(data, {tag}, where)
    value = data[tag]
    if tag == _FLOAT_KEY:
        return _decode_float(value, where)
    if not isinstance(value, list):
        raise DecodeError(f"{where}: {tag} must hold a list, got {type(value).__name__}")
    if tag == _COMPLEX_KEY:
        if len(value) != 2:
            raise DecodeError(f"{where}: a complex number needs [real, imag], got {value!r}")
        return complex(_decode_float(value[0], where), _decode_float(value[1], where))
    if tag == _LIST_KEY:
        return [_decode(v, f"{where}[{i}]") for i, v in enumerate(value)]
    return _decode_dict_items(value, where)


def _decode_dict_items(items: list[Any], where: str) -> dict[Any, Any]:
    out: dict[Any, Any] = {}
    for item in items:
        if not (isinstance(item, list) and len(item) == 2):
            raise DecodeError(f"{where}: dict items must be [key, value] pairs, got {item!r}")
        key = _decode(item[0], f"{where} key")
        try:
            out[key] = _decode(item[1], f"{where}[{key!r}]")
        except TypeError:
            raise DecodeError(f"{where}: dict key {key!r} is not hashable") from None
    return out


def _decode(data: Any, where: str) -> Any:
    if data is None or isinstance(data, (bool, int, float, str)):
        return data
    if isinstance(data, list):
        return tuple(_decode(v, f"{where}[{i}]") for i, v in enumerate(data))
    if isinstance(data, dict):
        tag = next((t for t in _TAGS if t in data), None)
        if tag is None:
            return {k: _decode(v, f"{where}[{k!r}]") for k, v in data.items()}
        return _decode_tagged(data, tag, where)
    raise DecodeError(f"{where}: {type(data).__name__} is not JSON data")


MAX_NUMBER_DIGITS = 1000
"""Longest number token a log may hold (a 128-bit seed entropy has 39 digits): longer ones are
refused before conversion, whose cost grows with the square of the length."""

MAX_DEPTH = 100
"""Deepest nesting of arrays and objects a record may have (records nest a handful deep)."""

_LONG_NUMBER = re.compile(rb"(?<![0-9.eE+-])[0-9.eE+-]{%d}" % MAX_NUMBER_DIGITS)
"""A run of number characters that may hold a token longer than allowed. Matches start only
where a run starts, so the search is linear in the message (from every digit it was
quadratic in the number lengths: half the decoding time of a log of 100-variable states)."""


def _reject_constant(name: str) -> None:
    raise DecodeError(f"{name} is not valid JSON (non-finite numbers are written as tags)")


def _parse_int(token: str) -> int:
    if len(token) > MAX_NUMBER_DIGITS:
        raise DecodeError(f"an integer of {len(token)} digits (at most {MAX_NUMBER_DIGITS} "
                          "are accepted)")
    return int(token)


def _parse_float(token: str) -> float:
    if len(token) > MAX_NUMBER_DIGITS:
        raise DecodeError(f"a number of {len(token)} characters (at most {MAX_NUMBER_DIGITS} "
                          "are accepted)")
    return float(token)


def _depth_exceeds(text: str | bytes, limit: int) -> bool:
    """Whether brackets outside strings nest deeper than ``limit`` (a linear scan, so deep
    nesting is refused before the recursive parser could meet it)."""
    data = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    if data.count(b"[") + data.count(b"{") <= limit:
        return False
    depth = 0
    in_string = escaped = False
    for byte in data:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:  # quote
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):
            depth += 1
            if depth > limit:
                return True
        elif byte in (0x5D, 0x7D):
            depth -= 1
    return False


def parse(data: bytes | str) -> Any:
    """Strict JSON (no NaN tokens) with bounded nesting and number lengths, tags left as they
    are: what a reader keeps of a record whose classes it cannot decode.

    :raises DecodeError: for invalid JSON, nesting deeper than :data:`MAX_DEPTH` or a number
        longer than :data:`MAX_NUMBER_DIGITS`.
    """
    if _depth_exceeds(data, MAX_DEPTH):
        raise DecodeError(f"data nested more than {MAX_DEPTH} deep: not a run record")
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
    # the number hooks cost a Python call per number: only where a long one may be
    hooks = ({"parse_int": _parse_int, "parse_float": _parse_float}
             if _LONG_NUMBER.search(raw) else {})
    try:
        return json.loads(data, parse_constant=_reject_constant, **hooks)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DecodeError(f"not valid JSON: {exc}") from None
    except (RecursionError, ValueError) as exc:  # what json itself raises beyond its limits
        raise DecodeError(f"not readable JSON: {exc}") from None


def loads(data: bytes | str, upgrade: Callable[[Any], Any] | None = None) -> Any:
    """Decode what :func:`dumps` wrote.

    :param upgrade: applied to the parsed JSON before decoding (records of an older format).
    :raises DecodeError: for invalid JSON or data that is not an encoding of records (nested
        too deeply, numbers too long: see :func:`parse`).
    """
    parsed = parse(data)
    try:
        return from_jsonable(parsed if upgrade is None else upgrade(parsed))
    except RecursionError:
        raise DecodeError("data nested too deeply to be a run record") from None


# -- the plain view (``--json``) ----------------------------------------------------------------
def to_plain(obj: Any) -> Any:
    """The codec's plain view of ``obj``: what :func:`to_jsonable` writes with the tags taken
    off (arrays as nested lists, records as objects, non-finite numbers as ``null``, complex
    numbers as ``[re, im]``). It is what ``--json`` prints; :func:`from_plain` reads it back
    into a record class."""
    return _untag(to_jsonable(obj))


def _untag(data: Any) -> Any:
    if isinstance(data, list):
        return [_untag(v) for v in data]
    if not isinstance(data, dict):
        return None if isinstance(data, str) and data in _NONFINITE else data
    if _ARRAY_KEY in data or _SCALAR_KEY in data:
        value = _decode(data, "plain view")
        return _plain_numbers(value.tolist() if isinstance(value, np.ndarray) else value.item())
    if _FLOAT_KEY in data:
        return None
    if _COMPLEX_KEY in data:
        return [_untag(v) for v in data[_COMPLEX_KEY]]
    if _LIST_KEY in data:
        return _untag(data[_LIST_KEY])
    if _DICT_KEY in data:
        return {str(_untag(k)): _untag(v) for k, v in data[_DICT_KEY]}
    if _ENUM_KEY in data:
        return data["name"]
    return {k: _untag(v) for k, v in data.items() if k != TYPE_KEY}


def _plain_numbers(value: Any) -> Any:
    """Nested lists of numbers with non-finite floats as None and complex as [re, im]."""
    if isinstance(value, list):
        return [_plain_numbers(v) for v in value]
    if isinstance(value, complex):
        return [_plain_numbers(value.real), _plain_numbers(value.imag)]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def from_plain(cls: type, data: Any) -> Any:
    """Rebuild an instance of attrs class ``cls`` from its :func:`to_plain` view, guided by the
    field types (nested records, tuples of records, optional records).

    :raises DecodeError: when the data does not fit the class.
    """
    return _structure(cls, data, cls.__qualname__)


def _structure(tp: Any, data: Any, where: str) -> Any:
    if data is None:
        return None
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        records = [a for a in args if isinstance(a, type) and attrs.has(a)]
        return _structure(records[0], data, where) if len(records) == 1 else data
    if origin is tuple and args and isinstance(data, list):
        item = args[0]
        return tuple(_structure(item, v, f"{where}[{i}]") for i, v in enumerate(data))
    if not (isinstance(tp, type) and attrs.has(tp)):
        return data
    if not isinstance(data, dict):
        raise DecodeError(f"{where}: expected an object for {tp.__qualname__}, got {data!r}")
    fields = {f.name: f for f in attrs.fields(_resolved(tp)) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise DecodeError(f"{where}: {tp.__qualname__} has no field(s) {', '.join(unknown)}")
    kwargs = {fields[name].alias: _structure(fields[name].type, value, f"{where}.{name}")
              for name, value in data.items()}
    try:
        return tp(**kwargs)
    except Exception as exc:  # the class refuses the data: bad data, not a crash
        raise DecodeError(f"{where}: cannot rebuild {tp.__qualname__}: "
                          f"{type(exc).__name__}: {exc}") from None


class _Unresolved:
    """Stands for a name an annotation uses that its module imports only for type checking."""


def _resolved(cls: type) -> type:
    """``cls`` with its string annotations resolved to types (``attrs.resolve_types``); a name
    its module does not define at run time (imported for type checking only) resolves to
    :class:`_Unresolved`, so the other fields still get their types."""
    missing: dict[str, Any] = {}
    while True:
        try:
            return attrs.resolve_types(cls, localns=missing)
        except NameError as exc:
            if exc.name is None or exc.name in missing:
                return cls
            missing[exc.name] = _Unresolved


# -- JSON Schema ------------------------------------------------------------------------------
def json_schema_for(cls: type) -> dict[str, Any]:
    """A JSON Schema (draft 2020-12) of how instances of attrs class ``cls`` are encoded.

    The schema keeps to the subset Foxglove reads to name message fields: every property has
    a single ``type``, arrays hold numbers, strings, booleans or objects (never arrays), objects
    list their ``properties``. A field whose type cannot be said that way (``Any``, a union of
    unrelated types, a nested tuple) is left out of ``properties``; it is still written and
    allowed. The schema describes values as present: a null in an optional field, or a
    non-finite float (written as a string or a ``__float__`` tag), is outside it.
    """
    if not (isinstance(cls, type) and attrs.has(cls)):
        raise TypeError(f"json_schema_for() needs an attrs class, got {cls!r}")
    return {"$schema": JSON_SCHEMA_DRAFT, **_object_schema(cls, ())}


def _object_schema(cls: type, seen: tuple[type, ...]) -> dict[str, Any]:
    tag = type_tag(cls)
    properties: dict[str, Any] = {TYPE_KEY: {"type": "string", "const": tag}}
    required = [TYPE_KEY]
    for field in attrs.fields(cls):
        if not field.init:
            continue
        required.append(field.name)
        schema = _schema_for_type(_annotation(cls, field), (*seen, cls))
        if schema is not None:
            properties[field.name] = schema
    doc = (cls.__doc__ or "").strip().splitlines()
    return {"type": "object", "title": tag, "description": doc[0] if doc else tag,
            "properties": properties, "required": required}


def _annotation(cls: type, field: attrs.Attribute) -> Any:
    """A field's type (``None`` where it cannot be resolved, see :func:`_resolved`)."""
    annotation = attrs.fields_dict(_resolved(cls))[field.name].type
    return None if isinstance(annotation, str) or annotation is _Unresolved else annotation


def _array_schema(kind: str | None, tag: str) -> dict[str, Any]:
    """Schema of an encoded numpy array (``tag`` = ``__ndarray__``) or scalar (``__scalar__``)."""
    properties: dict[str, Any] = {tag: {"type": "string"}}
    if tag == _ARRAY_KEY:
        properties["shape"] = {"type": "array", "items": {"type": "integer"}}
    item = {"f": "number", "c": "number", "b": "boolean", "i": "integer"}.get(kind or "")
    if item is not None:
        for name in ("real", "imag") if kind == "c" else ("data",):
            properties[name] = {"type": "array", "items": {"type": item}}
            if item == "number":
                properties[name]["description"] = ("non-finite values are the strings NaN, "
                                                    "Infinity and -Infinity")
    return {"type": "object", "properties": properties, "required": [tag]}


def _dtype_kind(scalar_type: Any) -> str | None:
    """Kind letter of a numpy scalar type used in an annotation, ``None`` if not specific."""
    for base, kind in ((np.bool_, "b"), (np.complexfloating, "c"), (np.floating, "f"),
                       (np.integer, "i")):
        if isinstance(scalar_type, type) and issubclass(scalar_type, base):
            return kind
    return None


def _ndarray_kind(args: tuple[Any, ...]) -> str | None:
    """Dtype kind of ``NDArray[np.float64]`` = ``ndarray[shape, dtype[np.float64]]``."""
    dtype_args = typing.get_args(args[1]) if len(args) == 2 else ()
    return _dtype_kind(dtype_args[0]) if dtype_args else None


def _array_of(item: dict[str, Any] | None) -> dict[str, Any] | None:
    """An array schema, unless its items are unknown or arrays themselves (Foxglove reads no
    nested arrays)."""
    if item is None or item["type"] == "array":
        return None
    return {"type": "array", "items": item}


def _tuple_schema(args: tuple[Any, ...], seen: tuple[type, ...]) -> dict[str, Any] | None:
    if len(args) == 2 and args[1] is Ellipsis:
        return _array_of(_schema_for_type(args[0], seen))
    schemas = [_schema_for_type(a, seen) for a in args]
    if not schemas or any(s != schemas[0] for s in schemas):
        return None
    schema = _array_of(schemas[0])
    return None if schema is None else {**schema, "minItems": len(args), "maxItems": len(args)}


_SIMPLE = {bool: "boolean", int: "integer", float: "number", str: "string"}


def _class_schema(tp: type, seen: tuple[type, ...]) -> dict[str, Any] | None:
    if tp in _SIMPLE:
        return {"type": _SIMPLE[tp]}
    if tp is complex:
        return {"type": "object",
                "properties": {_COMPLEX_KEY: {"type": "array", "items": {"type": "number"}}}}
    if tp is dict:
        return {"type": "object", "properties": {}}
    if tp is np.ndarray:
        return _array_schema(None, _ARRAY_KEY)
    if attrs.has(tp):
        if tp in seen:  # a recursive type: name its class, do not expand it again
            return {"type": "object", "properties": {TYPE_KEY: {"type": "string"}}}
        return _object_schema(tp, seen)
    if issubclass(tp, enum.Enum):
        return {"type": "object", "title": type_tag(tp), "properties": {
            _ENUM_KEY: {"type": "string", "const": type_tag(tp)},
            "name": {"type": "string", "enum": [m.name for m in tp]}}}
    if issubclass(tp, np.generic):
        return _array_schema(_dtype_kind(tp), _SCALAR_KEY)
    return None


def _schema_for_type(tp: Any, seen: tuple[type, ...]) -> dict[str, Any] | None:
    """Schema of one annotated type, or ``None`` where it cannot be said in Foxglove's subset."""
    if isinstance(tp, type):
        return _class_schema(tp, seen)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            return _schema_for_type(options[0], seen)
        return {"type": "number"} if set(options) <= {int, float} else None
    if origin is typing.Literal:
        kinds = {_SIMPLE.get(type(a)) for a in args}
        if len(kinds) != 1 or None in kinds:
            return None
        return {"type": kinds.pop(), "enum": list(args)}
    if origin is np.ndarray:
        return _array_schema(_ndarray_kind(args), _ARRAY_KEY)
    if origin is tuple:
        return _tuple_schema(args, seen)
    if origin is list:
        inner = _array_of(_schema_for_type(args[0], seen)) if args else None
        return None if inner is None else {"type": "object", "properties": {_LIST_KEY: inner}}
    if origin is dict:
        return {"type": "object", "properties": {}}
    return None
