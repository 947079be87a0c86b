"""Adaptive ensemble size (``adaptive_ensemble``): calls of fewer realizations, the per-arc
choice, the budget, and logs whose coarse steps differ in size."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from coarseframe import CoarseTimestepper, InputError, Registry
from coarseframe.log import LogError, Recorder, read_log
from coarseframe.log.replay import ReplayTimestepper
from coarseframe.results import CoarseStep
from coarseframe.run import TraceConfig, run_trace
from old_logs import assert_replays_every_record, assert_resumes_from_its_first_half

ADAPTIVE = {"model": "no-oxidation-kmc", "model_params": {"sites": 20_000, "realizations": 40},
            "continuator_params": {"p_range": (4.5, 30), "max_points": 8,
                                   "adaptive_ensemble": True},
            "seed": 3, "executor": "serial"}
"""A short KMC trace along the lower branch (about 3 s on one core): its arcs near the fold
run all 40 realizations, those of the smooth stretch after it 10 or 11."""


@pytest.fixture(autouse=True)
def quiet_estimator() -> None:
    # at 100,000 sites a kr perturbation moves only some realizations on the upper branch
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)


@pytest.fixture(scope="module")
def adaptive_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    path = tmp_path_factory.mktemp("adaptive") / "adaptive.mcap"
    with Recorder(path) as recorder:
        run_trace(TraceConfig(**ADAPTIVE), observers=[recorder])
    return path


def sizes(path: Path) -> list[int]:
    return [step.realizations for step in read_log(path).records("coarse_step")]


def test_fewer_realizations_are_a_prefix_of_the_whole_call() -> None:
    model = Registry().create("timestepper", "no-oxidation-kmc", sites=10_000, realizations=8)
    with CoarseTimestepper(model, seed=5, executor="serial") as phi:
        seed = phi.next_seed()
        whole = phi([0.3], 5.0, seed=seed)
        part = phi([0.3], 5.0, seed=seed, realizations=3)
        phi.ensemble = 5
        default = phi([0.3], 5.0, seed=seed)
        assert phi.runs == 8 + 3 + 5 and phi.calls == 3
    assert np.array_equal(part.samples, whole.samples[:3])
    assert np.array_equal(default.samples, whole.samples[:5])
    assert part.realizations == 3 and default.realizations == 5


@pytest.mark.parametrize("count", [0, 9, 2.5, True])
def test_an_ensemble_size_outside_the_budget_is_refused(count: object) -> None:
    model = Registry().create("timestepper", "no-oxidation-kmc", sites=1000, realizations=8)
    with CoarseTimestepper(model, seed=5, executor="serial") as phi:
        with pytest.raises(InputError, match=r"ensemble size = .* must be an integer in 1\.\.8"):
            phi.ensemble = count
        with pytest.raises(InputError, match=r"ensemble size = .* in 1\.\.8"):
            phi([0.3], 5.0, realizations=count)


@pytest.mark.parametrize("option, value, message", [
    ("ensemble_min", 1, "ensemble_min = 1"),
    ("ensemble_min", 2.5, "ensemble_min must be an integer, got 2.5"),
    ("ensemble_noise", 0.0, "ensemble_noise = 0.0"),
    ("ensemble_noise", 1.5, "ensemble_noise = 1.5"),
    ("realization_budget", -1, "realization_budget = -1"),
    ("bounded_end", "maybe", "bounded_end must be true or false, got 'maybe'"),
    ("inner_points", 2, "inner_points must be true or false, got 2"),
])
def test_bad_option_values_are_refused_naming_the_option(option: str, value: object,
                                                         message: str) -> None:
    with pytest.raises(InputError, match=message):
        Registry().create("continuator", "feedback", **{option: value})


def test_a_trace_varies_its_ensemble_per_arc_and_counts_the_runs(adaptive_log: Path) -> None:
    counts = sizes(adaptive_log)
    assert min(counts) == 10 and max(counts) == 40, "the arcs should use several sizes"
    assert counts[-1] == 10 and any(10 < n < 40 for n in counts)
    log = read_log(adaptive_log)
    branch = log.records("stop")[-1].branch
    start = sum(pt.realization_runs for pt in branch.points[:2])
    assert start == 40 * sum(pt.coarse_steps for pt in branch.points[:2])
    assert branch.realization_runs == sum(counts) - start
    for point in branch.points[2:]:  # every coarse step of an arc has the arc's size
        assert point.realization_runs % point.coarse_steps == 0
        assert 10 <= point.realization_runs // point.coarse_steps <= 40


def test_the_same_seed_gives_the_same_adaptive_trace(adaptive_log: Path) -> None:
    branch = run_trace(TraceConfig(**ADAPTIVE))
    assert branch == read_log(adaptive_log).records("stop")[-1].branch


def test_a_log_of_varying_ensembles_replays_and_resumes(adaptive_log: Path,
                                                        tmp_path: Path) -> None:
    assert_replays_every_record(adaptive_log)
    assert_resumes_from_its_first_half(adaptive_log, tmp_path)


def test_replay_refuses_a_step_of_another_size() -> None:
    model = Registry().create("timestepper", "no-oxidation-kmc", sites=1000, realizations=8)
    with CoarseTimestepper(model, seed=2, executor="serial") as phi:
        recorded = phi([0.3], 5.0, realizations=4)
    replaying = ReplayTimestepper(model, [recorded], seed=2)
    with pytest.raises(LogError, match=r"samples of shape \(4, 1\) recorded, \(8, 1\) expected"):
        replaying([0.3], 5.0)


def test_exact_models_run_their_one_realization_whatever_the_option() -> None:
    config = {"model": "no-oxidation-ode", "continuator_params": {"p_range": (2, 30)}}
    off = run_trace(TraceConfig(**config))
    params = {**config["continuator_params"], "adaptive_ensemble": True, "ensemble_min": 5}
    on = run_trace(TraceConfig(**{**config, "continuator_params": params}))
    assert on == off and len(on.folds) == 2
    assert on.realization_runs == on.coarse_steps


def test_the_trace_stops_once_its_realization_budget_is_spent() -> None:
    params = {**ADAPTIVE["continuator_params"], "realization_budget": 500}
    branch = run_trace(TraceConfig(**{**ADAPTIVE, "continuator_params": params}))
    assert branch.stop_reason == "budget" and len(branch.points) < 8
    last = branch.points[-1].realization_runs
    assert branch.realization_runs - last < 500 <= branch.realization_runs


def test_coarse_steps_of_any_size_round_trip_through_the_log(adaptive_log: Path) -> None:
    steps = read_log(adaptive_log).records("coarse_step")
    assert all(isinstance(s, CoarseStep) and s.samples.shape == (s.realizations, 1)
               for s in steps)


@pytest.mark.parametrize("value, read", [("false", False), ("TRUE", True), (0, False), (1, True),
                                         (False, False)])
def test_an_on_off_option_reads_true_false_and_one_zero(value: object, read: bool) -> None:
    """``bool("false")`` is true: a switch parses its text instead (and refuses the rest)."""
    assert Registry().create("continuator", "feedback", bounded_end=value).bounded_end \
        is read
    from coarseframe.jacobian import FiniteDifference

    assert FiniteDifference(far_side=value).far_side is read
    assert FiniteDifference(one_sided=value).one_sided is read
    with pytest.raises(InputError, match="one_sided must be true, false or auto, got 'often'"):
        FiniteDifference(one_sided="often")
