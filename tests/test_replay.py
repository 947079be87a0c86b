"""Replay, resume and show: traces redone from their logs, killed traces continued."""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import attrs
import numpy as np
import pytest
from coarseframe_no_oxidation_kmc import NoOxidationKMC
from coarseframe_no_oxidation_ode import NoOxidationODE

from coarseframe import serialize
from coarseframe.results import StepDecision, Stop
from coarseframe.results import LoopIteration
from coarseframe.design import Design, DiscreteLQR, PolePlacement
from coarseframe.results import Linearization, SteadyState
from coarseframe.log import LogError, Recorder, TruncatedLogWarning, read_log
from coarseframe.log.replay import check_replay, redesign, replay, resume
from coarseframe.log.show import INTERRUPTED, branch_from_log, rebuild_branch
from coarseframe.observe import Collect
from coarseframe.results import Branch, BranchPoint, CoarseStep, Seed, SpecialPoint
from coarseframe.run import TraceConfig, run_trace

KMC = {"model": "no-oxidation-kmc", "model_params": {"sites": 100_000, "realizations": 20},
       "continuator_params": {"p_range": (2, 30), "max_points": 30}, "seed": 3,
       "executor": "serial"}
"""A quick KMC trace past the upper fold (about 2.5 s on one core, 30 points)."""


def entries(path: Path) -> list[tuple[str, Any]]:
    return [(e.topic, e.record) for e in read_log(path).entries]


def record_trace(config: TraceConfig, path: Path) -> tuple[Branch, list[tuple[str, Any]], float]:
    keep = Collect()
    started = time.perf_counter()
    with Recorder(path) as recorder:
        branch = run_trace(config, observers=[recorder, keep])
    return branch, keep.records, time.perf_counter() - started


@attrs.frozen
class Run:
    config: TraceConfig
    path: Path
    branch: Branch
    live: list[tuple[str, Any]]
    seconds: float


@pytest.fixture(scope="module")
def kmc_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    config = TraceConfig(**KMC)
    path = tmp_path_factory.mktemp("kmc") / "kmc.mcap"
    return Run(config, path, *record_trace(config, path))


@pytest.fixture
def no_simulator(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every KMC and ODE simulation fail loudly."""
    def refuse(*args: Any) -> Any:
        raise AssertionError("the simulator was called")

    for cls in (NoOxidationKMC, NoOxidationODE):
        for name in ("lift", "evolve", "evolve_counted", "restrict"):
            if hasattr(cls, name):
                monkeypatch.setattr(cls, name, refuse)


RECORD_TYPES = {TraceConfig, CoarseStep, SteadyState, Linearization, LoopIteration,
                StepDecision, Stop}
"""What every trace's log holds; feedback traces add Design, most add SpecialPoint."""


def assert_record_types(records: list[tuple[str, Any]], *extra: type) -> None:
    assert {*RECORD_TYPES, *extra} <= {type(r) for _, r in records}
    reasons = {r.reason for t, r in records if t == "branch_point"}
    assert {"start", "accepted"} <= reasons


# -- round trip and replay ------------------------------------------------------------------
@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_ode_trace_reads_back_and_replays_identically(tmp_path: Path, continuator: str,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    config = TraceConfig(model="no-oxidation-ode", continuator=continuator,
                         continuator_params={"p_range": (2, 30)}, seed=1)
    path = tmp_path / "ode.mcap"
    branch, live, _ = record_trace(config, path)
    assert_record_types(live, SpecialPoint, *([Design] if continuator == "feedback" else []))
    assert len(branch.folds) == 2 and branch.stop_reason == "p_range"
    assert entries(path) == live
    assert read_log(path).records("stop")[-1].branch == branch
    assert branch_from_log(path) == branch
    assert attrs.evolve(rebuild_branch(read_log(path)), stop_reason="p_range") == branch
    calls = []
    evolve = NoOxidationODE.evolve
    monkeypatch.setattr(NoOxidationODE, "evolve", lambda *a: calls.append(a) or evolve(*a))
    report = check_replay(path)
    assert report.matched, report.mismatches
    assert report.branch == branch and report.recorded == report.replayed
    assert not calls, "replay must not simulate"


def test_kmc_trace_reads_back_equal(kmc_run: Run) -> None:
    assert_record_types(kmc_run.live, Design)
    assert len(kmc_run.branch.points) >= 12, "the test needs a run of some length"
    assert entries(kmc_run.path) == kmc_run.live
    assert branch_from_log(kmc_run.path) == kmc_run.branch
    rebuilt = rebuild_branch(read_log(kmc_run.path))
    assert rebuilt.stop_reason == INTERRUPTED
    assert attrs.evolve(rebuilt, stop_reason=kmc_run.branch.stop_reason) == kmc_run.branch
    # the KMC counts its events: each coarse step's are logged, and those after the start
    # add up to the branch's (the rebuilt branch's sum, equal above), rejected steps and
    # detectors' solves included
    assert all(step.events > 0 for step in read_log(kmc_run.path).records("coarse_step"))
    assert kmc_run.branch.events > sum(pt.events for pt in kmc_run.branch.points[2:]) > 0


def test_kmc_replay_reproduces_every_decision_without_the_simulator(
        kmc_run: Run, no_simulator: None) -> None:
    replayed = Collect()
    branch = replay(kmc_run.path, observers=[replayed])
    assert branch == kmc_run.branch
    for topic in ("coarse_step", "estimate", "design", "closed_loop", "branch_point", "special_point",
                  "stop"):
        assert replayed.of(topic) == [r for t, r in kmc_run.live if t == topic], topic


def test_a_loop_fit_trace_replays_without_the_simulator(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """``loop_fit``'s carried models are rebuilt from the recorded steps alone: the replay
    makes the same decisions (its config records the option, which old configs lack and
    default to off)."""
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    params = {**KMC["continuator_params"], "loop_fit": True, "max_points": 12}
    config = TraceConfig(**{**KMC, "continuator_params": params})
    path = tmp_path / "loop_fit.mcap"
    branch, live, _ = record_trace(config, path)
    for cls in (NoOxidationKMC, NoOxidationODE):
        for name in ("lift", "evolve", "restrict"):
            monkeypatch.setattr(cls, name, lambda *args: pytest.fail("simulated"))
    replayed = Collect()
    assert replay(path, observers=[replayed]) == branch
    assert replayed.of("branch_point") == [r for t, r in live if t == "branch_point"]


def test_a_finished_log_resumes_to_its_branch_without_simulating(
        kmc_run: Run, no_simulator: None, tmp_path: Path) -> None:
    out = tmp_path / "again.mcap"
    assert resume(kmc_run.path, out) == kmc_run.branch
    assert entries(out) == kmc_run.live
    with pytest.raises(LogError, match="is the log being resumed"):
        resume(kmc_run.path, kmc_run.path)


def test_redesign_on_recorded_models(kmc_run: Run, tmp_path: Path) -> None:
    """The run is a default feedback trace of a stochastic model, so its designs are LQR's
    (``noisy_lqr``): redesigned with a dearer input they change; the run's own designer
    gives its gains back; pole placement redesigns them too."""
    designs = read_log(kmc_run.path).records("design")
    assert {d.method for d in designs} == {"dlqr"}
    dear = redesign(kmc_run.path, DiscreteLQR(r_weight=10.0))
    assert [r.recorded for r in dear] == list(designs) and [r.index for r in dear] == list(
        range(len(designs)))
    assert all(r.redesigned is not None and r.redesigned.spectral_radius < 1 for r in dear)
    assert any(not np.allclose(r.redesigned.K, r.recorded.K) for r in dear)
    for result in redesign(kmc_run.path, DiscreteLQR())[:3]:
        assert result.redesigned is not None
        np.testing.assert_allclose(result.redesigned.K, result.recorded.K, rtol=1e-9)
    placed = redesign(kmc_run.path, PolePlacement(poles=(0.5, 0.4)))
    assert any(r.redesigned is not None and r.redesigned.method != "dlqr" for r in placed)
    ode = tmp_path / "newton.mcap"
    record_trace(TraceConfig(model="no-oxidation-ode", continuator="newton",
                             continuator_params={"p_range": (2, 4), "max_points": 4}, seed=1), ode)
    with pytest.raises(LogError, match="holds no design records"):
        redesign(ode, DiscreteLQR())


# -- divergence, truncation and failures ----------------------------------------------------
def copy_log(source: Path, target: Path, change: Any = lambda topic, record: record,
             keep: int | None = None) -> Path:
    """Write ``source``'s records (changed by ``change``, the first ``keep``) to ``target``;
    ``keep`` leaves the copy unfinished, as a killed run's log."""
    recorder = Recorder(target)
    for topic, record in entries(source)[:keep]:
        recorder.notify(topic, change(topic, record))
    if keep is None:
        recorder.close()
    else:
        recorder.flush()
    return target


def test_replay_reports_where_it_diverges(tmp_path: Path) -> None:
    config = TraceConfig(model="no-oxidation-ode", continuator="newton",
                         continuator_params={"p_range": (2, 30), "max_points": 8}, seed=1)
    branch, _, _ = record_trace(config, tmp_path / "run.mcap")
    other = attrs.evolve(config, continuator_params={"p_range": (2, 30), "max_points": 8,
                                                     "step": 0.3})
    tampered = copy_log(tmp_path / "run.mcap", tmp_path / "tampered.mcap",
                        lambda t, r: other if t == "config" else r)
    with pytest.raises(LogError, match=r"replay diverged at coarse step \d+: x = .* requested, "
                                       r".* recorded"):
        replay(tampered)
    elsewhere = copy_log(tmp_path / "run.mcap", tmp_path / "elsewhere.mcap",
                         lambda t, r: attrs.evolve(other, versions={
                             **r.versions, "blas": "openblas 0.0 SomeOtherCPU"})
                         if t == "config" else r)
    with pytest.raises(LogError, match=r"diverged at coarse step \d+: .* \(the log was "
                                       r"written under BLAS openblas 0.0 SomeOtherCPU, this "
                                       r"machine runs openblas"):
        replay(elsewhere)
    fewer = attrs.evolve(config, continuator_params={"p_range": (2, 30), "max_points": 6})
    shorter = copy_log(tmp_path / "run.mcap", tmp_path / "shorter.mcap",
                       lambda t, r: fewer if t == "config" else r)
    with pytest.raises(LogError, match="the run finished after .* coarse steps the log recorded"):
        replay(shorter)
    cut = copy_log(tmp_path / "run.mcap", tmp_path / "cut.mcap",
                   keep=len(entries(tmp_path / "run.mcap")) // 2)
    with pytest.warns(TruncatedLogWarning), pytest.raises(LogError, match="resume continues"):
        replay(cut)
    with pytest.warns(TruncatedLogWarning):
        assert resume(cut, tmp_path / "resumed.mcap") == branch


def test_replay_ends_on_the_recorded_simulator_failure(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    evolve = NoOxidationODE.evolve

    def fails_above_10(self: Any, state: Any, p: float, *args: Any) -> Any:
        if p > 10:
            raise RuntimeError("solver blew up")
        return evolve(self, state, p, *args)

    monkeypatch.setattr(NoOxidationODE, "evolve", fails_above_10)
    config = TraceConfig(model="no-oxidation-ode", continuator="newton",
                         continuator_params={"p_range": (2, 30)}, seed=1)
    branch, live, _ = record_trace(config, tmp_path / "fails.mcap")
    assert branch.stop_reason == "simulator_error"
    assert [r.reason for t, r in live if t == "error"] == ["simulator_error"]
    monkeypatch.setattr(NoOxidationODE, "evolve", lambda *a: pytest.fail("simulated"))
    report = check_replay(tmp_path / "fails.mcap")
    assert report.matched and report.branch == branch and report.recorded["error"] == 1


def test_show_rebuilds_an_interrupted_branch_and_says_so(kmc_run: Run, tmp_path: Path) -> None:
    decisions = [i for i, (t, r) in enumerate(kmc_run.live)
                 if t == "branch_point" and r.accepted]
    cut = copy_log(kmc_run.path, tmp_path / "cut.mcap", keep=decisions[12] + 1)
    with (pytest.warns(TruncatedLogWarning, match="ends before its footer"),
          pytest.warns(TruncatedLogWarning, match="no stop record.* 13 point")):
        branch = branch_from_log(cut)
    assert branch.points == kmc_run.branch.points[:13]
    assert branch.stop_reason == INTERRUPTED and branch.model == "no-oxidation-kmc"
    assert branch.parameter == "kr" and branch.continuator == "feedback"
    assert branch.folds == kmc_run.branch.folds[:1]


def test_logs_that_are_not_traces_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "steps.mcap"
    with Recorder(path) as recorder:
        recorder.notify("coarse_step", CoarseStep(x=[0.5], p=3.0, horizon=0.5, mean=[0.5],
                                                  stderr=[0.0], samples=[[0.5]],
                                                  seed=Seed(1, (0,))))
    for action in (branch_from_log, replay, lambda p: resume(p, tmp_path / "out.mcap")):
        with pytest.raises(LogError, match="holds no trace configuration"):
            action(path)
    assert not (tmp_path / "out.mcap").exists()


# -- the kill test ----------------------------------------------------------------------------
class Announce:
    """The killed child's observer: says when the run has started, then prints every accepted
    point as JSON, after the recorder (the observer before it) has flushed it."""

    def notify(self, topic: str, record: Any) -> None:
        if topic == "config":
            print("ready", flush=True)
        elif topic == "branch_point" and record.accepted:
            print(serialize.dumps(record.point).decode(), flush=True)


def child(path: str) -> None:
    """Body of the process the kill test kills."""
    logging.disable(logging.WARNING)
    with Recorder(path) as recorder:
        run_trace(TraceConfig(**KMC), observers=[recorder, Announce()])


@pytest.mark.slow  # five paper-like KMC traces killed and resumed: minutes
def test_killed_traces_keep_their_points_and_resume_to_the_uninterrupted_branch(
        kmc_run: Run, tmp_path: Path) -> None:
    """SIGKILL the trace at 5 random moments spread over its run (fixed RNG): each log holds
    every point the child had announced, and resuming it gives the uninterrupted run's branch
    and a log equal to the uninterrupted run's.

    A moment is "a random time, up to one mean point interval, after the child announced its
    n-th point" with n drawn over the whole branch: wall-clock delays alone would bunch up in
    the start-up phase on a fast machine and run past the end on a loaded one."""
    rng = np.random.default_rng(20240611)
    points = len(kmc_run.branch.points)
    assert points >= 10, "the test needs a run of some length"
    after = np.sort(rng.choice(points - 3, size=5, replace=False))
    delays = rng.uniform(0.0, kmc_run.seconds / points, size=after.size)
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
            "import test_replay; test_replay.child(sys.argv[1])")
    kept = []
    for kill, (n, delay) in enumerate(zip(after, delays, strict=True)):
        path = tmp_path / f"killed{kill}.mcap"
        with subprocess.Popen([sys.executable, "-c", code, str(path)],
                              stdout=subprocess.PIPE, text=True) as proc:
            assert proc.stdout is not None
            assert proc.stdout.readline().strip() == "ready"
            lines = [proc.stdout.readline() for _ in range(n)]
            time.sleep(delay)
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            lines += proc.stdout.read().splitlines()
            printed = [serialize.loads(line) for line in lines]
        assert proc.returncode == -signal.SIGKILL, "the child must still have been running"
        assert all(isinstance(point, BranchPoint) for point in printed)
        with pytest.warns(TruncatedLogWarning):
            branch = branch_from_log(path)
        assert branch.points[:len(printed)] == tuple(printed), "a converged point was lost"
        assert branch.points == kmc_run.branch.points[:len(branch.points)]
        with pytest.warns(TruncatedLogWarning):
            resumed = resume(path, tmp_path / f"resumed{kill}.mcap")
        assert resumed == kmc_run.branch
        assert entries(tmp_path / f"resumed{kill}.mcap") == kmc_run.live
        kept.append(len(branch.points))
    assert len(set(kept)) >= 3 and max(kept) > points / 2, f"points kept: {kept}"
