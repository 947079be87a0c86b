"""Logs of older format versions, read in today's record vocabulary.

Format 3 (slow subspaces) changed two defaults of the arclength continuators, the estimator
and the step norm; older configs get the old values written out (:func:`_format_2`).

Format 2 (coarseframe 0.2) moved every record class into :mod:`coarseframe.results`, renamed
fields to one vocabulary (``x_stderr``, ``covariance``, ``coarse_steps``, B of shape (m,)) and
replaced folds by special points (topic ``fold`` became ``special_point``). A format-1 message
is translated at the JSON level, before decoding, so the records of an old log equal those a
run of today's code announces: replay and resume of old logs go on working. Nothing that a
format-1 log did not record is invented: a fold's ``x_stderr`` (not recorded then) reads back
as NaN.
"""

from __future__ import annotations

from typing import Any

from coarseframe.serialize import TYPE_KEY

_RESULTS = "coarseframe.results"

_FORMAT_1_CLASSES: dict[str, tuple[str, dict[str, str]]] = {
    "coarseframe.estimate:SteadyState": (
        f"{_RESULTS}:SteadyState",
        {"stderr": "x_stderr", "cov": "covariance", "steps": "coarse_steps"}),
    "coarseframe.estimate:Linearization": (
        f"{_RESULTS}:Linearization",
        {"phi": "base_mean", "phi_stderr": "base_stderr", "cov": "covariance",
         "steps": "coarse_steps"}),
    "coarseframe.estimate:Spectrum": (f"{_RESULTS}:Spectrum", {}),
    "coarseframe.design:Design": (f"{_RESULTS}:Design", {}),
    "coarseframe.design:Controllability": (f"{_RESULTS}:Controllability", {}),
    "coarseframe.design:UncontrollableMode": (f"{_RESULTS}:UncontrollableMode", {}),
    "coarseframe.correct:LoopIteration": (f"{_RESULTS}:LoopIteration", {}),
    "coarseframe.continuation:StepDecision": (f"{_RESULTS}:StepDecision", {}),
    "coarseframe.continuation:Stop": (f"{_RESULTS}:Stop", {}),
    "coarseframe.results:Fold": (f"{_RESULTS}:SpecialPoint", {}),
    "coarseframe.results:Branch": (f"{_RESULTS}:Branch", {"folds": "special_points"}),
}
"""Format-1 class tag -> (today's tag, {old field: new field})."""

_FORMAT_1_TOPICS = {"fold": "special_point"}


def topic(name: str, version: int) -> str:
    """Today's name of a topic written by format ``version``."""
    return _FORMAT_1_TOPICS.get(name, name) if version < 2 else name


def record(data: Any, version: int) -> Any:
    """The encoded record ``data`` (parsed JSON) of format ``version``, in today's terms."""
    if version < 2:
        data = _format_1(data)
    return _format_2(data) if version < 3 else data


def _format_2(data: Any) -> Any:
    """Format 3 made the slow subspace the continuators' default estimator and measured steps
    by the root-mean-square norm; configs of older logs say what their runs used (dense
    finite differences, the Euclidean norm), so replay and resume redo them."""
    if not (isinstance(data, dict) and data.get(TYPE_KEY) == "coarseframe.run:TraceConfig"
            and data.get("continuator") in ("feedback", "newton")):
        return data
    params = {"rms_steps": False, **(data.get("continuator_params") or {})}
    data = {**data, "continuator_params": params}
    if data.get("estimator") is None:
        data["estimator"] = {TYPE_KEY: "coarseframe.run:Choice", "name": "finite-difference",
                             "params": {}}
    return data


def _format_1(data: Any) -> Any:
    if isinstance(data, list):
        return [_format_1(item) for item in data]
    if not isinstance(data, dict):
        return data
    data = {key: _format_1(value) for key, value in data.items()}
    tag = data.get(TYPE_KEY)
    if tag == "coarseframe.continuators:Start":
        return {**data, "transient": 0.0}  # format 1 started by plain simulation
    if tag not in _FORMAT_1_CLASSES:
        return _config(data) if tag == "coarseframe.run:TraceConfig" else data
    new_tag, renamed = _FORMAT_1_CLASSES[tag]
    data = {renamed.get(key, key): value for key, value in data.items()}
    data[TYPE_KEY] = new_tag
    if tag == "coarseframe.results:Fold":
        shape = data["x"].get("shape", [0]) if isinstance(data.get("x"), dict) else [0]
        data.update(kind="fold", detector="fold",
                    x_stderr={"__ndarray__": "float64", "shape": shape,
                              "data": ["NaN"] * int(shape[0])})
    return data


def _config(data: dict[str, Any]) -> dict[str, Any]:
    """Format 1 set the fold refinements as a continuator option (today the fold detector has
    them, with more for exact models), judged steps by their turn from the secant alone, and
    its default start simulated without a transient phase: its configs say so explicitly, so
    replay and resume redo what the run did."""
    if data.get("start") is None:
        data = {**data, "start": {TYPE_KEY: "coarseframe.continuators:Start", "transient": 0.0}}
    if data.get("continuator") not in ("feedback", "newton"):
        return data
    params = dict(data.get("continuator_params") or {})
    refinements = params.pop("fold_refinements", 3)
    params["turn_from_tangent"] = False
    fold = {TYPE_KEY: "coarseframe.run:Choice", "name": "fold",
            "params": {"refinements": refinements, "exact_refinements": refinements}}
    return {**data, "continuator_params": params, "detectors": [fold]}
