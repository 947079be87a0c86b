"""The JSON codec of run records: exact round trips, the class allow-list, JSON Schemas."""

from __future__ import annotations

import enum
import json
import math
import sys
import textwrap
from typing import Any, Literal

import attrs
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import NDArray

from coarseframe import serialize
from coarseframe.errors import InputError
from coarseframe.log import topic_schema
from coarseframe.results import CoarseStep, Seed, array_field
from coarseframe.serialize import DecodeError, dumps, from_jsonable, json_schema_for, loads

serialize.allow_module(__name__)  # the record classes below live in this test module


def _arrays_equal(a: NDArray[Any], b: NDArray[Any]) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and bool(
        np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


_by_value = attrs.cmp_using(eq=_arrays_equal)


class Colour(enum.Enum):
    RED = "red"
    GREEN = 2


class Level(enum.IntEnum):
    LOW = 1
    HIGH = 2


class Mode(enum.StrEnum):
    FAST = "fast"


@attrs.frozen
class Node:
    """A recursive record."""

    name: str
    weight: float
    children: tuple[Node, ...] = ()
    colour: Colour = Colour.RED


@attrs.frozen
class Sample:
    """A record with one field of every kind the schema builder knows."""

    values: NDArray[np.float64] = array_field()
    counts: NDArray[np.int64] = attrs.field(eq=_by_value)
    flags: NDArray[np.bool_] = attrs.field(eq=_by_value)
    spectrum: NDArray[np.complex128] = attrs.field(eq=_by_value)
    label: Literal["a", "b"]
    pair: tuple[float, float]
    tags: list[int]
    extra: dict[str, Any]
    maybe: float | None
    anything: Any
    nested: tuple[tuple[int, ...], ...]
    node: Node
    level: Level
    unresolved: Missing  # a name the schema builder cannot resolve
    _private: int = 0
    derived: int = attrs.field(init=False, default=attrs.Factory(lambda self: len(self.tags),
                                                                 takes_self=True))


@attrs.frozen
class Clash:
    """A record whose field ``p`` is a string where CoarseStep's is a number."""

    p: str


def _sample(**changes: Any) -> Sample:
    fields = dict(values=[[0.5, np.nan], [np.inf, -np.inf]], counts=np.array([1, -2, 3]),
                  flags=np.array([[True], [False]]),
                  spectrum=np.array([1 + 2j, complex(np.inf, np.nan)]), label="a",
                  pair=(1.0, -2.5), tags=[1, 2], extra={"k": (1, [2.0])}, maybe=None,
                  anything={1: "one"}, nested=((1, 2), ()),
                  node=Node("root", 1.0, (Node("leaf", -0.5, colour=Colour.GREEN),)),
                  level=Level.HIGH, unresolved=Mode.FAST, private=7)
    fields.update(changes)
    return Sample(**fields)


def same(a: Any, b: Any) -> bool:
    """Equal and of the same types all the way down (NaN equals NaN)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return _arrays_equal(a, b)
    if isinstance(a, np.generic):
        return _arrays_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, complex):
        return same(a.real, b.real) and same(a.imag, b.imag)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    return bool(a == b)


def round_trip(value: Any) -> Any:
    return loads(dumps(value))


def strict_json(data: bytes) -> Any:
    """Parse as standard JSON: NaN and Infinity tokens are refused."""
    def refuse(token: str) -> None:
        raise AssertionError(f"non-standard JSON token {token}")

    return json.loads(data, parse_constant=refuse)


# -- round trips --------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [
    None, True, False, 0, -5, 2**70, 1.5, -0.0, math.nan, math.inf, -math.inf,
    complex(1, -2), complex(math.inf, math.nan), "text", "NaN", "", (), (1, 2.5, "a"),
    [1, (2, [3])], [], {"a": 1, "b": [None]}, {1: "x", (1, 2): [3], None: 0.5},
    {"__type__": "not a class", "__list__": 1}, {"__ndarray__": 1},
    Colour.RED, Colour.GREEN, Level.LOW, Mode.FAST,
    np.float64(0.25), np.float32(np.nan), np.int8(-128), np.uint64(2**64 - 1), np.bool_(True),
    np.complex64(complex(1, np.inf)),
], ids=repr)
def test_values_round_trip_exactly(value: Any) -> None:
    data = dumps(value)
    strict_json(data)
    assert same(loads(data), value)


@pytest.mark.parametrize("array", [
    np.array([0.5, np.nan, np.inf, -np.inf, -0.0]),
    np.arange(12, dtype=np.float32).reshape(3, 4) / 7,
    np.asfortranarray(np.arange(6.0).reshape(2, 3)),
    np.empty((0, 3)),
    np.array(3.5),
    np.array([np.iinfo(np.int64).min, np.iinfo(np.int64).max]),
    np.array([np.iinfo(np.uint64).max], dtype=np.uint64),
    np.array([-128, 127], dtype=np.int8),
    np.array([[True, False], [False, True]]),
    np.array([complex(np.nan, 1), complex(2, np.inf), complex(-np.inf, -0.0)]),
    np.array([1.5], dtype=np.float16),
    np.array([1.0], dtype=">f8"),
], ids=lambda a: f"{a.dtype}{a.shape}")
def test_arrays_keep_dtype_shape_and_nonfinite_values(array: NDArray[Any]) -> None:
    data = dumps(array)
    strict_json(data)
    back = loads(data)
    assert back.shape == array.shape
    assert back.dtype == array.dtype.newbyteorder("=")
    assert np.array_equal(back, array, equal_nan=array.dtype.kind in "fc")


_keys = st.sampled_from(["__type__", "__list__", "data", "a"]) | st.text(max_size=4) | \
    st.integers(-3, 3)
_leaves = (st.none() | st.booleans() | st.integers() | st.text(max_size=6)
           | st.floats(allow_nan=True, allow_infinity=True)
           | st.complex_numbers(allow_nan=True, allow_infinity=True)
           | hnp.arrays(st.sampled_from([np.float64, np.float32, np.int64, np.uint8, np.bool_,
                                         np.complex128]),
                        hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=3)))
_values = st.recursive(_leaves, lambda children: (
    st.lists(children, max_size=3) | st.lists(children, max_size=3).map(tuple)
    | st.dictionaries(_keys, children, max_size=3)), max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(_values)
def test_nested_values_round_trip(value: Any) -> None:
    assert same(round_trip(value), value)


def test_attrs_records_round_trip_to_equal_objects() -> None:
    step = CoarseStep(x=[0.5], p=3.9617, horizon=0.5, mean=[0.51], stderr=[np.nan],
                      samples=[[0.5], [0.52]], seed=Seed(2**100 + 3, (4, 5)))
    back = round_trip(step)
    assert back == step and type(back) is CoarseStep
    assert isinstance(back.seed.spawn_key, tuple)
    assert not back.mean.flags.writeable, "decoding goes through the class's converters"
    sample = _sample()
    back = round_trip(sample)
    assert back == sample
    assert back.node.children[0].colour is Colour.GREEN
    assert back.derived == 2 and back._private == 7
    assert type(back.tags) is list and type(back.pair) is tuple


def test_encoding_is_readable_json_with_class_tags() -> None:
    step = CoarseStep(x=[0.5], p=3.0, horizon=0.5, mean=[0.51], stderr=[0.0],
                      samples=[[0.51]], seed=Seed(1, (0,)))
    data = strict_json(dumps(step))
    assert data["__type__"] == "coarseframe.results:CoarseStep"
    assert data["mean"] == {"__ndarray__": "float64", "shape": [1], "data": [0.51]}
    assert data["seed"] == {"__type__": "coarseframe.results:Seed", "entropy": 1,
                            "spawn_key": [0]}
    assert "derived" not in strict_json(dumps(_sample())), "init=False fields are derived"


# -- what cannot be encoded ---------------------------------------------------------------------
def test_unsupported_values_name_their_place() -> None:
    with pytest.raises(TypeError, match=r"set at record\.extra\['k'\]\[1\]"):
        dumps(_sample(extra={"k": (1, {2})}))
    with pytest.raises(TypeError, match="dtype object"):
        dumps(np.array([object()]))
    with pytest.raises(TypeError, match="dtype <U1"):
        dumps(np.array(["a"]))


def test_a_class_defined_in_a_function_is_refused_when_writing() -> None:
    @attrs.frozen
    class Local:
        x: int

    with pytest.raises(TypeError, match="inside a function"):
        dumps(Local(1))


# -- the allow-list -----------------------------------------------------------------------------
def test_classes_outside_the_allowed_modules_are_never_imported(tmp_path: Any,
                                                                monkeypatch: Any) -> None:
    marker = tmp_path / "imported"
    (tmp_path / "cf_test_foreign_records.py").write_text(textwrap.dedent(f"""
        import pathlib
        import attrs
        pathlib.Path({str(marker)!r}).write_text("side effect")

        @attrs.frozen
        class Thing:
            x: int
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    data = {"__type__": "cf_test_foreign_records:Thing", "x": 1}
    with pytest.raises(DecodeError, match="not from an allowed module.*allow_module"):
        from_jsonable(data)
    assert not marker.exists() and "cf_test_foreign_records" not in sys.modules
    serialize.allow_module("cf_test_foreign_records")
    assert from_jsonable(data).x == 1 and marker.exists()


def test_installed_plugins_are_allowed_and_prefixes_stop_at_dots() -> None:
    assert {"coarseframe", "coarseframe_no_oxidation_ode",
            "coarseframe_no_oxidation_kmc"} <= serialize.allowed_modules()
    with pytest.raises(DecodeError, match="not from an allowed module"):
        from_jsonable({"__type__": "coarseframeevil:Thing"})
    with pytest.raises(InputError, match="not a dotted module name"):
        serialize.allow_module("../evil")


@pytest.mark.parametrize(("data", "message"), [
    ({"__type__": "no colon"}, "malformed type tag"),
    ({"__type__": "coarseframe.results:as_float_array"}, "does not name an attrs class"),
    ({"__type__": "coarseframe.results:Nope"}, "does not name an attrs class"),
    ({"__type__": "coarseframe.nonexistent_module:Thing"}, "cannot import module"),
    ({"__type__": "coarseframe.results:Seed", "entropy": 1, "spawn_key": [], "extra": 2},
     "has no field"),
    ({"__type__": "coarseframe.results:Seed", "entropy": 1}, "cannot rebuild"),
    ({"__enum__": f"{__name__}:Colour", "name": "BLUE"}, "has no member"),
    ({"__enum__": "coarseframe.results:Seed", "name": "X"}, "does not name an Enum"),
    ({"__ndarray__": "object", "shape": [1], "data": [1]}, "unsupported dtype"),
    ({"__ndarray__": "float64", "shape": [2], "data": [1.0]}, "do not fill shape"),
    ({"__ndarray__": "float64", "shape": [1], "data": ["nan"]}, "not a valid element"),
    ({"__ndarray__": "int8", "shape": [1], "data": [300]}, "do not fit dtype"),
    ({"__ndarray__": "bool", "shape": [1], "data": [1]}, "not a valid element"),
    ({"__ndarray__": "float64", "shape": [-1], "data": []}, "non-negative integers"),
    ({"__ndarray__": "float64", "data": []}, "expected the keys"),
    ({"__scalar__": "float64", "data": [1.0, 2.0]}, "exactly one value"),
    ({"__float__": "nan"}, "is not a float"),
    ({"__complex__": [1.0]}, r"needs \[real, imag\]"),
    ({"__dict__": [[{"__list__": [1]}, 2]]}, "not hashable"),
    ({"__dict__": [1]}, "pairs"),
    ({"__list__": 3}, "must hold a list"),
])
def test_malformed_data_gives_decode_errors(data: Any, message: str) -> None:
    with pytest.raises(DecodeError, match=message):
        from_jsonable(data)


@pytest.mark.parametrize("data", [b"{", b"NaN", b'{"a": Infinity}', b"\xff\xfe"])
def test_invalid_json_gives_decode_errors(data: bytes) -> None:
    with pytest.raises(DecodeError, match="not valid JSON"):
        loads(data)


def test_decode_errors_are_input_errors() -> None:
    assert issubclass(DecodeError, InputError)


# -- JSON Schema --------------------------------------------------------------------------------
_FOXGLOVE_TYPES = {"boolean", "string", "number", "integer", "object", "array"}


def assert_foxglove_readable(schema: dict[str, Any], path: str = "root") -> None:
    """The rules of Foxglove's JSON-Schema reader (mcap-support parseJsonSchema.ts)."""
    assert schema.get("type") == "object", f"{path}: must be an object schema"
    assert isinstance(schema.get("properties"), dict), f"{path}: needs properties"
    for name, field in schema["properties"].items():
        where = f"{path}.{name}"
        if "oneOf" in field:
            assert all(isinstance(alt.get("const"), (int, float)) for alt in field["oneOf"])
            continue
        assert field.get("type") in _FOXGLOVE_TYPES, f"{where}: type {field.get('type')!r}"
        if field["type"] == "object":
            assert_foxglove_readable(field, where)
        if field["type"] == "array":
            item = field["items"]
            assert item.get("type") in _FOXGLOVE_TYPES - {"array"}, f"{where}: nested array"
            if item["type"] == "object":
                assert_foxglove_readable(item, where + "[]")


def assert_conforms(value: Any, schema: dict[str, Any], path: str = "record") -> None:
    """``value`` satisfies the JSON-Schema keywords the codec's schemas use."""
    checks = {"object": lambda v: isinstance(v, dict), "array": lambda v: isinstance(v, list),
              "string": lambda v: isinstance(v, str), "boolean": lambda v: isinstance(v, bool),
              "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
              "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)}
    if "type" in schema:
        assert checks[schema["type"]](value), f"{path}: {value!r} is not {schema['type']}"
    assert "const" not in schema or value == schema["const"], f"{path}: const"
    assert "enum" not in schema or value in schema["enum"], f"{path}: enum"
    if isinstance(value, dict):
        missing = set(schema.get("required", ())) - set(value)
        assert not missing, f"{path}: missing {missing}"
        for name, sub in schema.get("properties", {}).items():
            if name in value:
                assert_conforms(value[name], sub, f"{path}.{name}")
    if isinstance(value, list):
        assert len(value) >= schema.get("minItems", 0)
        assert len(value) <= schema.get("maxItems", len(value))
        for i, item in enumerate(value):
            assert_conforms(item, schema.get("items", {}), f"{path}[{i}]")


def test_coarse_step_schema_describes_its_encoding() -> None:
    schema = json_schema_for(CoarseStep)
    assert schema["$schema"] == serialize.JSON_SCHEMA_DRAFT
    assert_foxglove_readable(schema)
    props = schema["properties"]
    assert props["__type__"]["const"] == "coarseframe.results:CoarseStep"
    assert props["p"] == {"type": "number"}
    assert props["samples"]["properties"]["data"]["items"] == {"type": "number"}
    assert props["seed"]["properties"]["spawn_key"] == {"type": "array",
                                                        "items": {"type": "integer"}}
    step = CoarseStep(x=[0.5], p=3.0, horizon=0.5, mean=[0.5], stderr=[0.01],
                      samples=[[0.49], [0.51]], seed=Seed(7, (1,)))
    assert_conforms(strict_json(dumps(step)), schema)


def test_schema_of_every_field_kind_is_foxglove_readable_and_fits_finite_records() -> None:
    schema = json_schema_for(Sample)
    assert_foxglove_readable(schema)
    props = schema["properties"]
    assert props["counts"]["properties"]["data"]["items"] == {"type": "integer"}
    assert props["flags"]["properties"]["data"]["items"] == {"type": "boolean"}
    assert set(props["spectrum"]["properties"]) == {"__ndarray__", "shape", "real", "imag"}
    assert props["label"] == {"type": "string", "enum": ["a", "b"]}
    assert props["pair"] == {"type": "array", "items": {"type": "number"}, "minItems": 2,
                             "maxItems": 2}
    assert props["tags"]["properties"]["__list__"]["items"] == {"type": "integer"}
    assert props["maybe"] == {"type": "number"}
    assert props["level"]["properties"]["name"]["enum"] == ["LOW", "HIGH"]
    children = props["node"]["properties"]["children"]["items"]
    assert children["properties"] == {"__type__": {"type": "string"}}, "recursion stops"
    for left_out in ("anything", "nested", "unresolved"):
        assert left_out not in props and left_out in schema["required"]
    finite = _sample(values=[[0.5]], spectrum=np.array([1j]), maybe=2.0,
                     node=Node("root", 1.0), anything="x")
    assert_conforms(strict_json(dumps(finite)), schema)


def test_schema_needs_an_attrs_class() -> None:
    with pytest.raises(TypeError, match="needs an attrs class"):
        json_schema_for(dict)


def test_topic_schema_merges_the_classes_a_topic_carries() -> None:
    schema = topic_schema("branch_point", [CoarseStep, Node, CoarseStep])
    assert_foxglove_readable(schema)
    assert {"x", "mean", "seed", "name", "children"} <= set(schema["properties"])
    assert "weight" in schema["properties"] and schema["required"] == ["__type__"]
    assert "coarseframe.results:CoarseStep" in schema["description"]
    assert_conforms(strict_json(dumps(Node("n", 1.0))), schema)
    merged = topic_schema("stop", [CoarseStep, Clash])
    assert "p" not in merged["properties"], "a property the classes disagree on is left out"
    assert_foxglove_readable(topic_schema("config", []))
