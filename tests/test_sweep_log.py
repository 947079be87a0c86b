"""The fold sweep's log: `fold-curve --sweep` logs its branch and every local trace as runs
of their own configurations, and its decisions on topic `sweep`; `show` reads the sweep back,
`replay` redoes every run, `resume` of a sweep cut short (killed, Ctrl-C'd, or with a failing
simulator) continues it to the uninterrupted sweep's result. The NO ODE (seconds), and a
noisy cusp normal form for the seeds."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import attrs
import pytest

from coarseframe import Registry, hookimpl, serialize
from coarseframe.cli import main
from coarseframe.errors import InputError
from coarseframe.folds import FoldDetector
from coarseframe.log import LogError, Recorder, read_log
from coarseframe.log.commands import Runs
from coarseframe.log.format import FORMAT_VERSION
from coarseframe.log.replay import check_replays
from coarseframe.log.show import log_command, split_runs, trace_config
from coarseframe.log.sweep import SweepLog, check_sweep, logged_sweep, read_sweep
from coarseframe.plugins import make_plugin_manager
from coarseframe.run import run_trace
from coarseframe.sweep import FoldSweep, SweepResult, SweepStart, child_seed, sweep_fold_curve
from test_curve_log import cut, interrupted
from test_replay import copy_log
from test_sweep import NoisyCusp

SWEEP = ["fold-curve", "no-oxidation-ode", "--second", "gamma", "--p-range", "0", "0.2",
         "--sweep", "--seed", "1"]


def swept(path: Path) -> SweepLog:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a cut log's truncation
        sweep = read_sweep(read_log(path))
    assert sweep is not None
    return sweep


def plain(result: SweepResult) -> Any:
    return json.loads(json.dumps(serialize.to_plain(result)))


@pytest.fixture(scope="module")
def sweep_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """The log of the NO ODE's sweep and the fold curve its --json wrote."""
    where = tmp_path_factory.mktemp("sweep")
    log, written = where / "sweep.mcap", where / "sweep.json"
    assert main([*SWEEP, "--out", str(log), "--json", str(written)]) == 0
    return log, json.loads(written.read_text())


def test_the_log_holds_the_command_the_branch_and_each_local_trace_as_a_run(
        sweep_log, ode) -> None:
    log, written = sweep_log
    run_log = read_log(log)
    assert run_log.format["format_version"] == str(FORMAT_VERSION) == "16"
    command = log_command(run_log)
    assert command.name == "fold-curve" and command.arguments["sweep"] is True
    assert command.arguments["seed"] == 1
    sweep = swept(log)
    assert sweep.sweep == FoldSweep() and sweep.start.second == "gamma"
    assert [f.p for f in sweep.start.folds] == pytest.approx([26.0204125, 3.9595875])
    runs = split_runs(run_log)
    assert trace_config(runs[0]) == trace_config(sweep.branch)
    # two local traces (one per fold) at each of the fold curve's 25 values, and the tries
    # past the cusp: how many of those there are turns on the last bits near the cusp (51
    # under OpenBLAS's SkylakeX kernels, 55 under its Haswell ones)
    assert len(runs) == 1 + len(sweep.traces) and len(sweep.traces) >= 2 * 25 + 1
    entropy = sweep.start.entropy
    assert trace_config(sweep.branch).seed == child_seed(entropy, 1 << 20)
    for local in sweep.traces:
        config = trace_config(local.log)
        assert config.model_params == {"gamma": local.value}
        assert config.seed == child_seed(entropy, local.index, local.number,
                                         *([local.attempt] if local.attempt else []))
        assert len(config.start.points) == 2 and config.start.polish == 8
        assert config.continuator_params["stop_on"] == ("fold",)
        assert [d.name for d in config.detectors] == ["fold"]
    result = sweep.result
    assert serialize.to_plain(result.curve) == written  # what --json wrote
    assert sweep.tried == result.tried
    # a value where no fold is taken is tried again, closer: 3 attempts at 0.125167
    assert [(v.index, v.attempt) for v in sweep.values if v.index in (21, 22)] == [
        (21, 0), (22, 0), (22, 1), (22, 2)]
    assert [sweep.taken(i) for i in (21, 22)] == [True, False]
    assert sweep.folds == result.folds
    # the logged sweep is the unlogged one: same seed, same runs, same result
    _, unlogged = sweep_fold_curve(ode, "gamma", p_range=(0.0, 0.2), seed=1)
    assert plain(unlogged) == plain(result)


def test_show_tells_the_sweep_its_local_traces_and_the_fold_curve(
        sweep_log, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log, written = sweep_log
    assert main(["show", str(log)]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert f"{log}: a fold sweep in gamma from gamma = 0.01 over [0, 0.2], following 2 " \
           "folds at kr = 26.0204, 3.95959; options: the defaults; seed entropy 1" in text
    assert f"{log} run 1 (the branch): no-oxidation-ode, newton continuation: 33 points, " \
           "2 folds; stopped: p_range" in text
    sweep = swept(log)
    values = len({local.value for local in sweep.traces})
    assert f"{log}: {len(sweep.traces)} local traces (runs 2 to {1 + len(sweep.traces)}) at " \
           f"{values} values of gamma:" in text
    assert "  gamma = 0.01095: run 2: 5 points, fold at kr = 23.8534 ± 1.3e-11; run 3: 4 " \
           "points, fold at kr = 3.9557 ± 7.4e-12 (taken)" in text
    assert "  gamma = 0.125167: run 46: 12 points, no fold, stopped: max_points; run 47 " \
           "(attempt 2): 12 points, no fold, stopped: max_points; run 48 (attempt 3): 12 " \
           "points, no fold, stopped: max_points (no fold taken)" in text
    assert f"{log}: the fold curve: 52 fold points at 26 values of gamma, stopped: vanished" \
        in text
    assert "  cusp: gamma = 0.124989 ± 9.9e-05 at theta=0.66667 kr=3.3749" in text
    assert captured.err == ""
    assert main(["show", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == written
    figure = tmp_path / "band.png"
    assert main(["show", str(log), "--plot", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_redoes_every_run_alone_and_a_local_trace_reruns_to_its_log(
        sweep_log, registry, capsys: pytest.CaptureFixture[str]) -> None:
    log, _ = sweep_log
    reports = check_replays(log)
    assert len(reports) == 1 + len(swept(log).traces)
    assert all(r.matched and r.recorded == r.replayed for r in reports)
    local = swept(log).traces[20]
    assert run_trace(trace_config(local.log), registry=registry) == local.outcome
    redone = check_sweep(log)  # the sweep's decisions redone from its replayed runs too
    assert redone.matched and [r.branch for r in redone.reports] == [r.branch for r in reports]
    assert plain(redone.result) == plain(swept(log).result)
    assert main(["replay", str(log)]) == 0
    text = capsys.readouterr().out
    assert text.count("every record identical") == len(reports)
    assert f"{log}: the sweep redone from its replayed runs; its decisions match the log: " \
           "every sweep record identical" in text


def test_replay_finds_a_changed_outcome_and_a_changed_option(
        sweep_log, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log, _ = sweep_log

    def outcome(topic: str, record: Any) -> Any:
        return attrs.evolve(record, tried=record.tried[:-1]) if isinstance(
            record, SweepResult) else record

    changed = copy_log(log, tmp_path / "outcome.mcap", outcome)
    assert not check_sweep(changed).matched
    assert main(["replay", str(changed)]) == 1
    text = capsys.readouterr().out
    assert "the sweep redone DIFFERS from the log" in text
    last = sum(entry.topic == "sweep" for entry in read_log(log).entries)  # the result's
    assert f"  mismatch: sweep: record {last} differs (SweepResult)" in text

    def spread(topic: str, record: Any) -> Any:
        return attrs.evolve(record, options={**record.options, "spread": 0.3}) if isinstance(
            record, SweepStart) else record

    with pytest.raises(LogError, match="replay diverged at run 2: the sweep asks for a local "
                                       "trace of another configuration"):
        check_sweep(copy_log(log, tmp_path / "spread.mcap", spread))


@pytest.mark.parametrize("fraction", [0.02, 0.5])
def test_a_killed_sweep_resumes_to_the_uninterrupted_sweep(
        sweep_log, tmp_path: Path, fraction: float, capsys: pytest.CaptureFixture[str]) -> None:
    """Cut in the branch's trace, or among the local traces."""
    log, written = sweep_log
    killed = cut(log, tmp_path / "killed.mcap", fraction)
    if fraction > 0.1:
        assert swept(killed).result is None
        assert 0 < len(swept(killed).traces) < len(swept(log).traces)
    resumed = tmp_path / "resumed.mcap"
    assert main(["resume", str(killed), "--out", str(resumed), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == written
    assert plain(swept(resumed).result) == plain(swept(log).result)
    assert read_log(resumed).counts() == read_log(log).counts()
    assert all(r.matched for r in check_replays(resumed))


@pytest.fixture
def failing(monkeypatch: pytest.MonkeyPatch) -> None:
    """The NO ODE's simulator fails at small kr for 0.06 < gamma < 0.09: a local trace's
    start (its polish) fails there."""
    from coarseframe_no_oxidation_ode import NoOxidationODE

    evolve = NoOxidationODE.evolve

    def fails(self: Any, state: Any, p: float, *args: Any) -> Any:
        if 0.06 < self.gamma < 0.09 and p < 5.0:
            raise RuntimeError("solver blew up")
        return evolve(self, state, p, *args)

    monkeypatch.setattr(NoOxidationODE, "evolve", fails)


def test_a_failing_simulator_leaves_a_log_that_replays_and_resumes(
        failing, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "fails.mcap"
    assert main([*SWEEP, "--out", str(log)]) == 0
    sweep = swept(log)
    failed = [t for t in sweep.traces if isinstance(t.outcome, str)]
    assert failed and all("RuntimeError: solver blew up" in t.outcome for t in failed)
    assert next(v for v in sweep.values if (v.index, v.attempt) == (
        failed[0].index, failed[0].attempt)).folds == ()  # a lost fold at that attempt
    reports = check_replays(log)
    assert all(r.matched for r in reports)
    assert [reports[t.run - 1].branch.stop_reason for t in failed] == ["error"] * len(failed)
    capsys.readouterr()
    assert main(["show", str(log)]) == 0
    assert f"run {failed[0].run}: SimulatorError: timestepper 'no-oxidation-ode'" in \
        capsys.readouterr().out
    killed = cut(log, tmp_path / "killed.mcap", 0.6)
    resumed = tmp_path / "resumed.mcap"
    assert main(["resume", str(killed), "--out", str(resumed)]) == 0
    assert plain(swept(resumed).result) == plain(sweep.result)


def test_ctrl_c_closes_the_sweep_log_with_its_local_traces_and_it_resumes(
        sweep_log, tmp_path: Path) -> None:
    """SIGINT once ten local traces are logged: one line, status 130, a closed log holding
    them, and its resume gives the uninterrupted sweep."""
    path = tmp_path / "interrupted.mcap"
    interrupted(SWEEP, path, 11)
    run_log = read_log(path)
    assert not run_log.truncated
    sweep = swept(path)
    assert sweep.result is None and len(sweep.traces) >= 10
    resumed = tmp_path / "resumed.mcap"
    assert main(["resume", str(path), "--out", str(resumed)]) == 0
    assert plain(swept(resumed).result) == plain(swept(sweep_log[0]).result)


class _NoisyCusp:
    @hookimpl
    def coarseframe_timesteppers(self) -> dict[str, type]:
        return {"noisy-cusp": NoisyCusp}


@pytest.fixture(scope="module")
def noisy() -> Registry:
    return Registry(make_plugin_manager(plugins=[_NoisyCusp()]))


def _noisy_sweep(noisy: Registry, run: Any, observers: Any, **options: Any) -> SweepResult:
    _, result = logged_sweep(run, "noisy-cusp", "b", params={"b": 1.0}, registry=noisy,
                             p_range=(0.0, 1.0), seed=5, executor="serial",
                             sweep=FoldSweep(direction=-1, steps=6, max_values=4, **options),
                             observers=observers)
    return result


def _recorded(noisy: Registry, path: Path, **options: Any) -> SweepResult:
    """A logged sweep of the noisy cusp from Python: run_trace with a recorder."""
    with Recorder(path) as recorder:
        return _noisy_sweep(noisy, lambda config, observers: run_trace(
            config, registry=noisy, observers=[*observers, recorder]), [recorder], **options)


@pytest.fixture(scope="module")
def noisy_log(noisy: Registry, tmp_path_factory: pytest.TempPathFactory
              ) -> tuple[Path, SweepResult]:
    path = tmp_path_factory.mktemp("noisy") / "noisy.mcap"
    return path, _recorded(noisy, path)


def _resumes_from_half(noisy: Registry, path: Path, result: SweepResult, tmp_path: Path,
                       **options: Any) -> None:
    """The log cut in the middle, resumed through Runs: the uninterrupted sweep's result
    and records (the simulated part draws the seeds it would have)."""
    killed = cut(path, tmp_path / "killed.mcap", 0.5)
    assert swept(killed).result is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        recorded = split_runs(read_log(killed))
    with Recorder(tmp_path / "resumed.mcap") as recorder:
        runs = Runs([recorder], noisy, recorded)
        resumed = _noisy_sweep(noisy, runs, [runs], **options)
        runs.check_exhausted()
    assert plain(resumed) == plain(result)
    assert read_log(tmp_path / "resumed.mcap").counts() == read_log(path).counts()


def test_a_noisy_sweep_resumed_from_its_log_draws_the_same_seeds(noisy, noisy_log,
                                                                 tmp_path: Path) -> None:
    """Cut among its local traces and resumed: the same fold points, errors and cusp."""
    path, result = noisy_log
    assert result.cusp is not None and len(result.values) == 5
    assert plain(swept(path).result) == plain(result)
    assert all(r.matched for r in check_replays(path, registry=noisy))
    _resumes_from_half(noisy, path, result, tmp_path)


def test_a_noisy_values_retries_are_runs_of_their_own_seeds(noisy, tmp_path: Path) -> None:
    """Local traces of 4 points miss their folds: each value is tried 3 times, every
    attempt's traces runs of their own fresh seeds, and the sweep, cut among them, resumes
    to its end."""
    path = tmp_path / "retries.mcap"
    result = _recorded(noisy, path, max_points=4)
    assert result.values == (1.0,) and result.curve.stop_reason == "vanished"
    logged = swept(path)
    assert [(t.index, t.attempt) for t in logged.traces] == [
        (i, a) for i in range(4) for a in range(3)]
    assert [(v.index, v.attempt, v.folds) for v in logged.values] == [
        (i, a, ()) for i in range(4) for a in range(3)]
    for local in logged.traces:
        assert trace_config(local.log).seed == child_seed(
            logged.start.entropy, local.index, local.number,
            *([local.attempt] if local.attempt else []))
    assert [logged.taken(i) for i in range(4)] == [False] * 4
    assert check_sweep(path, registry=noisy).matched
    _resumes_from_half(noisy, path, result, tmp_path, max_points=4)


def test_a_resume_whose_runs_diverge_says_so(noisy, noisy_log, tmp_path: Path) -> None:
    """Another seed makes other local traces: the resume stops at the first, it does not
    count it as a lost fold and go on."""
    recorded = split_runs(read_log(noisy_log[0]))
    with Recorder(tmp_path / "other.mcap") as recorder:
        runs = Runs([recorder], noisy, recorded)
        with pytest.raises(LogError, match="resume diverged at run 1"):
            logged_sweep(runs, "noisy-cusp", "b", params={"b": 1.0}, registry=noisy,
                         p_range=(0.0, 1.0), seed=6, executor="serial")


def test_a_logged_sweep_refuses_components_it_cannot_name(noisy) -> None:
    with pytest.raises(InputError, match="default newton continuator and fold detector"):
        logged_sweep(lambda config, observers: pytest.fail("ran"), "noisy-cusp", "b",
                     registry=noisy, sweep=FoldSweep(detector=FoldDetector(draws=100)))


def test_a_sweep_with_a_bad_second_parameter_leaves_no_log(tmp_path: Path,
                                                           capsys) -> None:
    out = tmp_path / "never.mcap"
    assert main(["fold-curve", "no-oxidation-ode", "--second", "beta", "--sweep", "--out",
                 str(out)]) == 2
    assert "not an option of the model" in capsys.readouterr().err and not out.exists()
    assert main([*SWEEP, "--option", "spread=0.9", "--out", str(out)]) == 2
    assert "spread" in capsys.readouterr().err and not out.exists()


def test_resume_of_a_sweep_logged_from_python_says_how(noisy_log, tmp_path: Path,
                                                       capsys) -> None:
    out = tmp_path / "resumed.mcap"
    assert main(["resume", str(noisy_log[0]), "--out", str(out)]) == 2
    assert "holds a fold sweep but no Command record" in capsys.readouterr().err
    assert not out.exists()
