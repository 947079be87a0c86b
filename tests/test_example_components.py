"""The out-of-tree example plugin (examples/components-plugin): its four components are found
through the entry point, show their options, and each changes a trace when chosen by name on
the command line, with no change to coarseframe.

Every trace is of the NO-oxidation ODE from the same seed, compared with the default trace
(feedback continuator, finite-difference estimator, pole placement, fold detector); each
still finds both ODE folds to 1e-6 relative.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from coarseframe.cli import main
from coarseframe.log import read_log

DISTRIBUTION = "coarseframe-example-components"
COMPONENTS = {("designer", "deadbeat"): ["pole", "rtol"],
              ("estimator", "richardson"): ["step", "factor", "min_quanta"],
              ("detector", "stability-change"): ["refinements", "z_min"],
              ("continuator", "damped-newton"): ["backtrack", "min_damping", "decrease",
                                                 "estimator", "detectors", "step"]}
ODE_FOLDS = (26.020412504, 3.959587496)


def trace(tmp_path_factory, *options: str):
    """Run ``coarseframe trace no-oxidation-ode --seed 1 OPTIONS``: (branch JSON, log)."""
    where = tmp_path_factory.mktemp("trace")
    log, out = where / "trace.mcap", where / "branch.json"
    assert main(["trace", "no-oxidation-ode", "--seed", "1", "--quiet", "--out", str(log),
                 "--json", str(out), *options]) == 0
    return json.loads(out.read_text()), read_log(log)


def assert_both_ode_folds(branch):
    folds = [sp["p"] for sp in branch["special_points"] if sp["kind"] == "fold"]
    assert folds == pytest.approx(ODE_FOLDS, rel=1e-6)


@pytest.fixture(scope="module")
def default(tmp_path_factory):
    return trace(tmp_path_factory)


def test_listed_with_the_distribution_and_their_options(capsys):
    assert main(["plugins", "--json"]) == 0
    rows = {(r["kind"], r["name"]): r for r in json.loads(capsys.readouterr().out)["components"]}
    for key in COMPONENTS:
        assert rows[key]["distribution"] == DISTRIBUTION, key
        assert rows[key]["plugin"] == "example-components"
        assert rows[key]["summary"]
    assert main(["plugins"]) == 0
    listing = capsys.readouterr().out
    for kind, name in COMPONENTS:
        assert any(line.split()[:3] == [kind, name, DISTRIBUTION]
                   for line in listing.splitlines()), (kind, name)
    for (kind, name), params in COMPONENTS.items():
        assert main(["plugins", "--options", name, "--json"]) == 0
        described = {d["name"]: d for d in json.loads(capsys.readouterr().out)[kind]}
        for param in params:
            assert described[param]["doc"], (name, param)  # every option says what it means
        assert main(["plugins", "--options", name]) == 0
        text = capsys.readouterr().out
        assert f"{kind} {name!r}" in text and all(f"  {p} = " in text for p in params)
    assert main(["plugins", "--options", "deadbeat"]) == 0
    assert "pole = 0.0  [0, 1)" in capsys.readouterr().out  # default and range


def test_default_trace_finds_both_folds(default):
    branch, _ = default
    assert_both_ode_folds(branch)
    assert branch["continuator"] == "feedback"


def test_estimator_richardson_changes_the_estimates(default, tmp_path_factory):
    branch, log = trace(tmp_path_factory, "--estimator", "richardson")
    assert_both_ode_folds(branch)
    base_branch, base_log = default
    estimates, base_estimates = log.records("estimate"), base_log.records("estimate")
    linearizations = [e for e in estimates if hasattr(e, "A")]
    assert {e.method for e in linearizations} == {"richardson"}
    # the default estimator: central differences, forward ones at the branch points
    assert {e.method for e in base_estimates if hasattr(e, "A")} == {"finite-difference",
                                                                    "forward-difference"}
    assert {e.coarse_steps for e in linearizations} == {8}  # 4 per direction vs 2 central
    # the same first point (the simulated start at kr = 2), a different estimate of A there
    first, base_first = linearizations[0], [e for e in base_estimates if hasattr(e, "A")][0]
    assert first.p == base_first.p and first.x == pytest.approx(base_first.x, abs=1e-9)
    assert first.A[0, 0] != base_first.A[0, 0]
    assert first.A[0, 0] == pytest.approx(base_first.A[0, 0], rel=1e-8)  # both accurate
    assert branch["coarse_steps"] != base_branch["coarse_steps"]
    assert log.records("config")[0].estimator.name == "richardson"


def test_designer_deadbeat_changes_the_gains(default, tmp_path_factory):
    branch, log = trace(tmp_path_factory, "--designer", "deadbeat")
    assert_both_ode_folds(branch)
    designs, base_designs = log.records("design"), default[1].records("design")
    assert designs and {d.method for d in designs} == {"deadbeat-acker"}
    assert all(np.all(d.requested_poles == 0) for d in designs)
    # the first step is the same arc in both traces: same model, different gains
    np.testing.assert_allclose(designs[0].A, base_designs[0].A, rtol=1e-6)
    assert not np.allclose(designs[0].K, base_designs[0].K, rtol=1e-3)
    assert designs[0].spectral_radius < 1e-6 < base_designs[0].spectral_radius
    # its own option, dotted: every pole at 0.2
    branch, log = trace(tmp_path_factory, "--designer", "deadbeat", "--option",
                        "designer.pole=0.2")
    assert_both_ode_folds(branch)
    assert all(np.allclose(d.requested_poles, [[0.2, 0.0]] * 2) for d in log.records("design"))


def test_detector_stability_change_adds_located_flips(default, tmp_path_factory):
    branch, log = trace(tmp_path_factory, "--detector", "fold", "--detector",
                        "stability-change")
    assert_both_ode_folds(branch)
    assert not [sp for sp in default[0]["special_points"] if sp["kind"] != "fold"]
    flips = [sp for sp in branch["special_points"] if sp["kind"] == "stability_change"]
    assert [sp["detector"] for sp in flips] == ["stability-change"] * 2
    # on the 1-D ODE, |mu| crosses 1 exactly at the folds: stable upper branch -> unstable
    # middle one at the upper fold, unstable -> stable lower branch at the lower one
    points = branch["points"]
    for flip, fold in zip(flips, ODE_FOLDS, strict=True):
        assert points[flip["after"]]["stable"] != points[flip["after"] + 1]["stable"]
        assert abs(flip["p"] - fold) <= max(flip["p_stderr"], 1e-9 * fold)
        assert flip["p"] == pytest.approx(fold, rel=1e-6)
        # refined: the bracket closed in (on an exact model onto one branch point at the lower
        # fold, where newton's fold detector reports +- 0 as well)
        assert 0 <= flip["p_stderr"] < 1e-5 * fold
    assert [sp.kind for sp in log.records("special_point")].count("stability_change") == 2
    # without refinement: the interpolation between the two accepted points only, with the
    # bracket's half-width as its (much larger, still honest) error
    branch, _ = trace(tmp_path_factory, "--detector", "fold", "--detector",
                      "stability-change", "--option", "stability-change.refinements=0")
    coarse = [sp for sp in branch["special_points"] if sp["kind"] == "stability_change"]
    for flip, fold in zip(coarse, ODE_FOLDS, strict=True):
        assert abs(flip["p"] - fold) <= flip["p_stderr"]
        assert flip["p_stderr"] > 1e-4


def test_continuator_damped_newton_traces_through_both_folds(default, tmp_path_factory):
    branch, log = trace(tmp_path_factory, "--continuator", "damped-newton")
    assert_both_ode_folds(branch)
    assert branch["continuator"] == "damped-newton"
    assert default[0]["continuator"] == "feedback"
    assert branch["coarse_steps"] != default[0]["coarse_steps"]
    assert log.records("config")[0].continuator == "damped-newton"
    assert not log.records("design")  # a Newton corrector designs no controller
    assert branch["points"][-1]["p"] == pytest.approx(30.0, abs=0.1)


def test_all_four_at_once(tmp_path_factory):
    """The continuator takes the plugin's estimator and detector (a designer is the feedback
    continuator's; damped-newton has none and says so)."""
    branch, log = trace(tmp_path_factory, "--continuator", "damped-newton", "--estimator",
                        "richardson", "--detector", "fold", "--detector", "stability-change")
    assert_both_ode_folds(branch)
    assert {sp["kind"] for sp in branch["special_points"]} == {"fold", "stability_change"}
    assert {e.method for e in log.records("estimate") if hasattr(e, "A")} == {"richardson"}
    assert main(["trace", "no-oxidation-ode", "--continuator", "damped-newton",
                 "--designer", "deadbeat", "--quiet"]) == 2
