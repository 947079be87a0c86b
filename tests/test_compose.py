"""Composition by name: a trace assembled from registered estimators, designers and detectors,
the detector seam, and the config that names them (hashable, logged, replayed)."""

from __future__ import annotations

import json

import attrs
import numpy as np
import pytest

from coarseframe import hookimpl, serialize
from coarseframe.arc import Arc, Scaling
from coarseframe.cli import main
from coarseframe.continuators import FeedbackContinuator, NewtonContinuator, Start
from coarseframe.correct import Correction
from coarseframe.detect import DetectionContext
from coarseframe.errors import InputError, SimulatorError
from coarseframe.folds import FoldDetector
from coarseframe.log import read_log
from coarseframe.log.replay import check_replay
from coarseframe.plugins import Registry, make_plugin_manager
from coarseframe.results import Branch, BranchPoint, Linearization, SpecialPoint, Stop
from coarseframe.run import Choice, TraceConfig, run_trace

ODE_FOLDS = (3.959587496, 26.020412504)
START = Start.from_points([0.034517], 29.996, [0.0372], 27.9)  # upper branch, going down


def trace_cli(tmp_path, *args: str) -> tuple[dict, object]:
    """Run ``coarseframe trace no-oxidation-ode`` with ``args``; the JSON branch and the log."""
    out, js = tmp_path / "run.mcap", tmp_path / "run.json"
    assert main(["trace", "no-oxidation-ode", "--seed", "1", "--quiet", "--out", str(out),
                 "--force", "--json", str(js), *args]) == 0  # --force: called again per test
    return json.loads(js.read_text()), read_log(out)


def fold_ps(data: dict) -> list[float]:
    return sorted(sp["p"] for sp in data["special_points"] if sp["kind"] == "fold")


def test_default_trace_names_its_components_and_finds_both_folds(tmp_path):
    data, run_log = trace_cli(tmp_path)
    assert fold_ps(data) == pytest.approx(ODE_FOLDS, rel=1e-9)
    config = run_log.records("config")[0]
    assert config.estimator is config.designer is config.detectors is None  # the defaults
    methods = {r.method for r in run_log.records("estimate") if isinstance(r, Linearization)}
    # the ODE is deterministic: central differences, forward ones at the branch points
    # (forward_points), whose base step the corrector has already taken
    assert methods == {"finite-difference", "forward-difference"}


def test_detector_none_finds_no_special_points_and_estimator_regression_is_used(tmp_path):
    data, run_log = trace_cli(tmp_path, "--detector", "none", "--estimator", "regression",
                              "--option", "estimator.points=2")
    assert data["special_points"] == []
    assert {r.method for r in run_log.records("estimate")
            if isinstance(r, Linearization)} == {"regression"}
    config = run_log.records("config")[0]
    assert config.estimator == Choice("regression", {"points": 2}) and config.detectors == ()


def test_designer_chosen_by_name_with_its_options(tmp_path):
    _, run_log = trace_cli(tmp_path, "--designer", "dlqr", "--option", "max_points=8")
    assert {d.method for d in run_log.records("design")} == {"dlqr"}
    _, run_log = trace_cli(tmp_path, "--designer", "pole-placement", "--option",
                           "designer.poles=0.3,0.2", "--option", "max_points=8")
    requested = {tuple(np.round(d.requested_poles[:2, 0], 6)) for d in run_log.records("design")}
    assert requested == {(0.3, 0.2)}


def test_options_of_a_default_detector_choose_it(tmp_path):
    refined, _ = trace_cli(tmp_path)
    rough, run_log = trace_cli(tmp_path, "--option", "fold.refinements=0")
    assert run_log.records("config")[0].detectors == (Choice("fold", {"refinements": 0}),
                                                      Choice("hopf", {}), Choice("flip", {}))
    errors = [abs(p - f) for p, f in zip(fold_ps(rough), ODE_FOLDS, strict=True)]
    assert max(errors) > 1e-6  # interpolation alone: refinement is what reaches 1e-9
    assert fold_ps(refined) == pytest.approx(ODE_FOLDS, rel=1e-9)


@pytest.mark.parametrize(("args", "message"), [
    (["--continuator", "newton", "--designer", "dlqr"], "continuator 'newton' takes no designer"),
    (["--designer", "magic"], "no designer named 'magic'; available: "),
    (["--detector", "magic"], "no detector named 'magic'"),
    (["--estimator", "stability", "--option", "estimator.factor=-1"], "factor = -1"),
    (["--estimator", "simulation"], "estimator Simulation cannot linearize"),
    (["--option", "designer.poles=0.1,0.05"], "needs --designer NAME"),
    (["--option", "bogus.x=1"], "no chosen component is called 'bogus'"),
    (["--option", "fold.bogus=1"], "detector 'fold' has no parameter 'bogus'"),
    (["--designer", "dlqr", "--option", "poles=0.1,0.05"], "poles configure the default"),
    (["--x-start", "0.5"], "--x-start needs --p-start"),
])
def test_component_mistakes_are_one_line_before_anything_runs(tmp_path, capsys, args, message):
    out = tmp_path / "never.mcap"
    assert main(["trace", "no-oxidation-ode", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_plugins_options_lists_meaning_default_and_range(capsys):
    assert main(["plugins", "--options", "feedback"]) == 0
    out = capsys.readouterr().out
    assert "continuator 'feedback'" in out
    assert "max_turn = 35.0  (0, 90]" in out and "largest angle (degrees)" in out
    assert "estimator = 'slow-subspace'" in out and "detectors = ('fold', 'hopf', 'flip')" in out
    assert main(["plugins", "--options", "fold", "--json"]) == 0
    listed = {p["name"]: p for p in json.loads(capsys.readouterr().out)["detector"]}
    assert listed["refinements"]["default"] == "3" and listed["refinements"]["accepted"] == "[0, 50]"
    assert main(["plugins", "--options", "nothing"]) == 2


# -- third-party components on a registry of their own -----------------------------------------
@attrs.frozen
class Midpoints:
    """Marks the middle of every step (a detector that needs no solving)."""

    def detect(self, context: DetectionContext) -> list[SpecialPoint]:
        first, last = context.points[-2:]
        return [SpecialPoint(kind="midpoint", x=(first.x + last.x) / 2, p=(first.p + last.p) / 2,
                             p_stderr=0.0, after=len(context.points) - 2, detector="midpoint")]


@attrs.frozen(kw_only=True)
class Picard(NewtonContinuator):
    """A continuator of a third party: the built-in driver with its own kind."""

    kind = "picard"


class ThirdParty:
    @hookimpl
    def coarseframe_detectors(self):
        return {"midpoint": Midpoints}

    @hookimpl
    def coarseframe_continuators(self):
        return {"picard": Picard}


def test_third_party_detector_and_continuator_through_the_registry():
    registry = Registry(make_plugin_manager(plugins=[ThirdParty()]))
    config = TraceConfig(model="no-oxidation-ode", continuator="picard",
                         continuator_params={"max_points": 6, "p_range": (2.0, 30.0)},
                         detectors=[Choice("midpoint"), Choice("fold")], start=START, seed=3)
    branch = run_trace(config, registry=registry)
    assert branch.continuator == "picard" and len(branch.points) == 6
    middles = [sp for sp in branch.special_points if sp.kind == "midpoint"]
    assert [sp.after for sp in middles] == [1, 2, 3, 4]
    assert middles[0].p == pytest.approx((branch.points[1].p + branch.points[2].p) / 2)


def test_components_as_objects_in_python(registry, ode):
    from coarseframe import CoarseTimestepper

    continuator = registry.create("continuator", "feedback", max_points=5,
                                  designer=registry.create("designer", "dlqr"),
                                  detectors=[registry.create("detector", "fold", refinements=0)])
    assert isinstance(continuator.stages().detectors[0], FoldDetector)
    branch = continuator.trace(CoarseTimestepper(ode), START)
    assert len(branch.points) == 5 and branch.stop_reason == "max_points"


def test_a_log_with_chosen_components_replays_record_for_record(tmp_path):
    trace_cli(tmp_path, "--estimator", "regression", "--designer", "dlqr",
              "--option", "max_points=6")
    report = check_replay(tmp_path / "run.mcap")
    assert report.matched, report.mismatches


# -- the detector seam --------------------------------------------------------------------------
def fold_points() -> tuple[BranchPoint, ...]:
    """Three points on p = 1 - x^2 around its fold at (0, 1), with exact tangents: at x the
    branch's linearization has A = 1 - 2x... chosen so [A - 1, B] t = 0 gives dp/dx = -2x."""
    points = []
    for x in (-0.3, -0.1, 0.2):
        # tangent (dx, dp) = (1, -2x): (A - 1) dx + B dp = 0 with B = 1, A - 1 = 2x
        points.append(BranchPoint(x=[x], x_stderr=[0.0], p=1 - x * x, p_stderr=0.0,
                                  eigenvalues=[1 + 2 * x], stable=x < 0, coarse_steps=1,
                                  A=[[1 + 2 * x]], A_stderr=[[0.0]], B=[1.0], B_stderr=[0.0]))
    return tuple(points)


def context(points, solver) -> DetectionContext:
    return DetectionContext(phi=None, points=points, scaling=Scaling(np.ones(2)),
                            tolerance=1e-12, solver=solver)


def test_fold_detector_sees_the_turn_and_keeps_it_when_a_solve_fails():
    def failing(arc: Arc):
        raise SimulatorError("the simulator blew up")

    ctx = context(fold_points(), failing)
    [fold] = FoldDetector().detect(ctx)
    assert fold.kind == "fold" and fold.detector == "fold" and fold.after == 1
    # Hermite interpolation between x = -0.1 and 0.2 (unit tangents times the chord)
    assert fold.p == pytest.approx(1.0, abs=1e-3) and fold.x[0] == pytest.approx(0.0, abs=0.05)
    assert isinstance(ctx.failure, SimulatorError)
    assert ctx.solve(None) is None  # no further solves once the simulator failed
    assert FoldDetector().detect(context(fold_points()[:2], failing)) == []  # no turn yet


# -- loose ends: hashable config, comparable corrections, closed stop reasons -------------------
def test_trace_config_is_hashable_by_value():
    a = TraceConfig(model="m", model_params={"x": 1, "y": (1, 2)}, seed=1,
                    detectors=[Choice("fold", {"refinements": 2})])
    b = TraceConfig(model="m", model_params={"y": (1, 2), "x": 1}, seed=1,
                    detectors=[Choice("fold", {"refinements": 2})])
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert hash(attrs.evolve(a, seed=2)) != hash(a)


def test_corrections_at_different_points_differ():
    one = Correction(True, "settled", 3, 3, np.array([1.0, 2.0]), np.eye(2))
    assert one == Correction(True, "settled", 3, 3, np.array([1.0, 2.0]), np.eye(2))
    assert one != Correction(True, "settled", 3, 3, np.array([1.0, 2.5]), np.eye(2))


def test_stop_reasons_are_a_closed_set():
    with pytest.raises(ValueError, match="stop reasons are p_range, max_points"):
        Stop("gave_up", "")
    assert Stop("interrupted", "Ctrl-C").reason == "interrupted"


def test_json_view_reads_back_into_the_branch(registry, ode):
    from coarseframe import CoarseTimestepper

    branch = FeedbackContinuator(max_points=5).trace(CoarseTimestepper(ode), START)
    text = json.dumps(serialize.to_plain(branch), allow_nan=False)
    assert serialize.from_plain(Branch, json.loads(text)) == branch
    with pytest.raises(InputError, match="Branch has no field"):
        serialize.from_plain(Branch, {**json.loads(text), "colour": "red"})
