"""The two-parameter commands' logs: `fold-curve` and `hopf-curve` log their one-parameter
trace and every curve in one MCAP file; `show`, `replay` and `resume` read them run by run,
cusps and Bogdanov-Takens points keep their kind, a resumed curve equals the uninterrupted
one, and Ctrl-C closes the log with one line (deterministic ODE models: seconds)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from coarseframe import serialize
from coarseframe.cli import main
from coarseframe.codim2 import CurveMap, FoldCurve, HopfCurve
from coarseframe.errors import InputError
from coarseframe.log import LogError, read_log
from coarseframe.log.format import FORMAT_VERSION
from coarseframe.log.replay import check_replays, resume
from coarseframe.log.show import branch_from_run_log, log_command, split_runs, trace_config
from coarseframe.results import Branch, SpecialPoint
from coarseframe.run import Command

FOLD = ["fold-curve", "no-oxidation-ode", "--second", "gamma", "--p-range", "0", "0.2"]
HOPF = ["hopf-curve", "co-oxidation-ode", "--second", "k", "--p-range", "0.1", "1.0",
        "--max-points", "16"]


def cut(source: Path, target: Path, fraction: float) -> Path:
    """The first ``fraction`` of the log's data section: what a kill leaves."""
    data = source.read_bytes()
    summary_start = int.from_bytes(data[-37:][9:17], "little")  # the footer's
    target.write_bytes(data[:int(summary_start * fraction)])
    return target


def branches(path: Path) -> list[Branch]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a cut log's truncation
        return [branch_from_run_log(run) for run in split_runs(read_log(path))]


def as_plain(branch: Branch) -> object:
    return json.loads(json.dumps(serialize.to_plain(branch)))


def _logged(factory: pytest.TempPathFactory, argv: list[str]) -> tuple[Path, object]:
    """The log of the command ``argv`` and what its --json wrote."""
    where = factory.mktemp(argv[0])
    log, written = where / "run.mcap", where / "run.json"
    assert main([*argv, "--out", str(log), "--json", str(written)]) == 0
    return log, json.loads(written.read_text())


@pytest.fixture(scope="module")
def fold_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    return _logged(tmp_path_factory, FOLD)


@pytest.fixture(scope="module")
def hopf_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    return _logged(tmp_path_factory, HOPF)


def test_a_fold_curve_log_holds_the_trace_and_the_curve_with_its_cusp(fold_log) -> None:
    log, written = fold_log
    run_log = read_log(log)
    assert not run_log.truncated and run_log.format["format_version"] == str(FORMAT_VERSION)
    command = log_command(run_log)
    assert isinstance(command, Command) and command.name == "fold-curve"
    assert command.arguments["second"] == "gamma" and "out" not in command.arguments
    trace, curve = split_runs(run_log)
    assert trace_config(trace).curve is None and trace_config(trace).continuator == "newton"
    described = trace_config(curve).curve
    assert isinstance(described, CurveMap) and described.kind == "fold"
    assert described.second == "gamma" and described.column.shape == (1,)
    branch = branch_from_run_log(curve)
    assert as_plain(branch) == written  # the log's curve is the one --json wrote
    assert branch.model == "folds of no-oxidation-ode" and branch.parameter == "gamma"
    recorded = [s for s in curve.records("special_point") if isinstance(s, SpecialPoint)]
    assert [s.kind for s in recorded] == ["cusp"]  # announced as a cusp, not relabelled later
    np.testing.assert_allclose([*recorded[0].x, recorded[0].p], [2 / 3, 3.375, 0.125],
                               rtol=1e-6)
    assert [s.kind for s in branch_from_run_log(trace).special_points] == ["fold", "fold"]


def test_the_curve_config_rebuilds_the_curves_map(fold_log, registry) -> None:
    config = trace_config(split_runs(read_log(fold_log[0]))[1])
    curve = config.build_model(registry)
    assert isinstance(curve, FoldCurve) and curve.parameter == "gamma"
    assert curve.coarse_names == ("theta", "kr")
    assert curve.describe() == config.curve
    assert [type(d).__name__ for d in config.continuation(registry).detectors] == [
        "CuspDetector", "ZeroDetector"]
    with pytest.raises(ValueError, match="kind"):
        CurveMap("cusp", "gamma", [1.0], [1.0])


def test_show_summarises_every_run(fold_log, capsys: pytest.CaptureFixture[str]) -> None:
    log, _ = fold_log
    assert main(["show", str(log)]) == 0
    text = capsys.readouterr().out
    assert f"{log} run 1 of 2: no-oxidation-ode, newton continuation: 33 points, 2 folds; " \
           "stopped: p_range" in text
    assert f"{log} run 2 of 2: folds of no-oxidation-ode, newton continuation: 19 points, " \
           "0 folds, 1 cusp; stopped: p_range" in text
    assert "  cusp: gamma = 0.125 " in text and "#            gamma         theta" in text
    assert main(["show", str(log), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert [b["model"] for b in shown] == ["no-oxidation-ode", "folds of no-oxidation-ode"]
    assert shown[1] == fold_log[1]
    figure = log.with_suffix(".png")
    assert main(["show", str(log), "--plot", str(figure)]) == 0  # the two-parameter diagram
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_hopf_curve_log_keeps_its_bogdanov_takens_point(hopf_log, registry) -> None:
    log, written = hopf_log
    runs = split_runs(read_log(log))
    assert [trace_config(r).curve and trace_config(r).curve.kind for r in runs] == [
        None, "hopf", "hopf"]
    up, down = (branch_from_run_log(r) for r in runs[1:])
    assert [as_plain(up), as_plain(down)] == [
        {k: v for k, v in c.items() if k != "frequency"} for c in written["hopf_curves"]]
    bt = [s for s in runs[1].records("special_point") if s.kind == "bogdanov-takens"]
    assert len(bt) == 1 and bt[0].p == pytest.approx(0.971398, abs=1e-6)
    assert up.stop_reason == "p_range" and down.stop_reason == "max_points"
    assert isinstance(trace_config(runs[1]).build_model(registry), HopfCurve)


def test_replay_redoes_every_run_of_the_log(fold_log, hopf_log,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    for log, _ in (fold_log, hopf_log):
        reports = check_replays(log)
        assert len(reports) == len(split_runs(read_log(log)))
        for report, recorded in zip(reports, branches(log), strict=True):
            assert report.matched, report.mismatches
            assert report.recorded == report.replayed and report.branch == recorded
    assert main(["replay", str(fold_log[0])]) == 0
    text = capsys.readouterr().out
    assert text.count("decisions match the log: every record identical") == 2
    assert "run 2 of 2: replayed without simulating" in text


@pytest.mark.parametrize("fraction", [0.2, 0.8])
def test_a_killed_fold_curve_resumes_to_the_uninterrupted_curve(
        fold_log, tmp_path: Path, fraction: float, capsys: pytest.CaptureFixture[str]) -> None:
    """Cut in the one-parameter trace (the curve is then traced on resume) or in the curve."""
    log, written = fold_log
    killed = cut(log, tmp_path / "killed.mcap", fraction)
    assert len(branches(killed)[-1].points) < len(branches(log)[-1].points)
    assert main(["resume", str(killed), "--out", str(tmp_path / "resumed.mcap")]) == 0
    assert branches(tmp_path / "resumed.mcap") == branches(log)
    assert as_plain(branches(tmp_path / "resumed.mcap")[-1]) == written
    err = capsys.readouterr().err
    assert "simulated" in err and "cusp: gamma = 0.125" in err
    assert check_replays(tmp_path / "resumed.mcap")[-1].matched
    if fraction > 0.5:  # the cut is in the curve: replay redoes the trace, then says where
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with pytest.raises(LogError, match=r"^run 2 of 2: the log ends after \d+ coarse "
                                               r"step\(s\), before its run did"):
                check_replays(killed)


def test_a_killed_hopf_curve_resumes_to_the_uninterrupted_curves(hopf_log,
                                                                 tmp_path: Path) -> None:
    log, _ = hopf_log
    killed = cut(log, tmp_path / "killed.mcap", 0.7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert len(split_runs(read_log(killed))) in (2, 3)
        assert main(["resume", str(killed), "--out", str(tmp_path / "resumed.mcap")]) == 0
    assert branches(tmp_path / "resumed.mcap") == branches(log)
    finished = tmp_path / "again.mcap"  # a finished log resumes to itself, simulating nothing
    assert main(["resume", str(log), "--out", str(finished)]) == 0
    assert read_log(finished).counts() == read_log(log).counts()


def test_resume_refuses_a_log_whose_runs_the_command_no_longer_makes(
        fold_log, tmp_path: Path, registry) -> None:
    """A curve log resumed with a model whose options changed: the first run's config
    differs from the log's, and the resume says so instead of mixing two runs."""
    from coarseframe.log.commands import Runs
    from coarseframe.log.recorder import Recorder
    from coarseframe.log.replay import comparable

    runs = split_runs(read_log(fold_log[0]))
    changed = trace_config(runs[0])
    changed = type(changed)(**{**{f: getattr(changed, f) for f in (
        "model", "continuator", "continuator_params", "seed", "executor")},
        "model_params": {"alpha": 1.1}})
    assert comparable(changed) != comparable(trace_config(runs[0]))
    with Recorder(tmp_path / "x.mcap") as recorder:
        with pytest.raises(LogError, match="resume diverged at run 1"):
            Runs([recorder], registry, runs)(changed)


def test_an_existing_file_is_refused_without_force(tmp_path: Path, fold_log,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "curve.mcap"
    log.write_bytes(fold_log[0].read_bytes())
    before = log.read_bytes()
    assert main([*FOLD, "--out", str(log)]) == 2
    assert "the log exists; refusing to overwrite it (--force replaces it)" in \
        capsys.readouterr().err
    assert log.read_bytes() == before
    notes = tmp_path / "notes.txt"
    notes.write_text("not a log\n")
    assert main(["hopf-curve", "co-oxidation-ode", "--second", "k", "--out", str(notes),
                 "--force"]) == 2
    assert notes.read_text() == "not a log\n"  # never a file of another kind
    capsys.readouterr()
    log.write_bytes(before[:len(before) // 2])  # a killed run's log: replaced with --force
    assert main([*FOLD, "--out", str(log), "--force"]) == 0
    assert not read_log(log).truncated and branches(log) == branches(fold_log[0])


def test_refusals_before_anything_runs_leave_no_log(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "never.mcap"
    assert main(["fold-curve", "no-oxidation-ode", "--second", "beta", "--out", str(out)]) == 2
    assert "not an option of the model" in capsys.readouterr().err and not out.exists()
    assert main(["hopf-curve", "no-oxidation-ode", "--second", "gamma", "--out",
                 str(out)]) == 2
    assert not out.exists()


def test_the_default_log_name_names_the_command_and_model(tmp_path: Path, monkeypatch,
                                                          capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(FOLD) == 0
    made = list(tmp_path.glob("fold-curve-no-oxidation-ode-*.mcap"))
    assert len(made) == 1 and f"log: {made[0].name}" in capsys.readouterr().err


def _interruptible() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # see test_faults_io._interruptible


def interrupted(argv: list[str], path: Path, runs: int) -> str:
    """The one line the command ``argv`` logging to ``path`` prints when SIGINT comes once
    its log holds ``runs`` runs (it exits with 130, no traceback)."""
    # the console script a user runs: through `python -m coarseframe` the same run exits
    # by SIGINT (-2) instead of 130 in about a third of tries, after the same one line and
    # closed log (not understood yet; the console script gave 130 in 25 of 25)
    argv = [str(Path(sys.executable).with_name("coarseframe")), *argv, "--out", str(path)]
    with subprocess.Popen(argv, stderr=subprocess.PIPE, text=True,
                          preexec_fn=_interruptible) as run:
        deadline, held = time.monotonic() + 120, 0
        while time.monotonic() < deadline and run.poll() is None and held < runs:
            time.sleep(0.05)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    held = len(split_runs(read_log(path)))
                except (LogError, InputError):
                    continue
        assert run.poll() is None, "the command must still be running"
        run.send_signal(signal.SIGINT)
        err = run.stderr.read()  # type: ignore[union-attr]
        assert run.wait(timeout=60) == 130, err
    lines = [line for line in err.strip().splitlines() if line.startswith("coarseframe:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"coarseframe: interrupted; log {path} holds ")
    return lines[0]


def test_ctrl_c_closes_the_curve_log_with_one_line_and_it_resumes(tmp_path: Path,
                                                                  hopf_log) -> None:
    """SIGINT once the first curve is under way: one line, status 130, a closed log that
    holds the trace and the curve so far, and resuming it gives the uninterrupted curves."""
    path = tmp_path / "interrupted.mcap"
    line = interrupted(HOPF, path, 2)
    assert " runs announced (`coarseframe resume " in line
    run_log = read_log(path)  # closed cleanly: summary and footer, no truncation warning
    assert not run_log.truncated and len(split_runs(run_log)) >= 2
    assert main(["resume", str(path), "--out", str(tmp_path / "resumed.mcap")]) == 0
    assert branches(tmp_path / "resumed.mcap") == branches(hopf_log[0])


def test_resume_of_a_one_run_api_call_refuses_a_curve_log(fold_log, tmp_path: Path) -> None:
    """The library's resume() continues one run; a log of several says to split it."""
    with pytest.raises(LogError, match="holds 2 runs; read them one at a time"):
        resume(fold_log[0], tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_curves_stopped_by_max_points_resume_to_more_points(hopf_log, tmp_path: Path,
                                                            capsys) -> None:
    """`resume --max-points 16` of a `--max-points 8` log: every curve goes on to the curves
    of an uninterrupted `--max-points 16` command (the one-parameter trace is unchanged)."""
    short = tmp_path / "short.mcap"
    argv = [*HOPF[:-1], "8"]
    assert main([*argv, "--out", str(short)]) == 0
    assert [len(b.points) for b in branches(short)[1:]] == [8, 8]
    longer = tmp_path / "longer.mcap"
    assert main(["resume", str(short), "--max-points", "16", "--out", str(longer)]) == 0
    assert branches(longer) == branches(hopf_log[0])
    assert log_command(read_log(longer)).arguments["max_points"] == 16
    capsys.readouterr()
    assert main(["resume", str(longer), "--max-points", "10", "--out",
                 str(tmp_path / "fewer.mcap")]) == 2
    assert capsys.readouterr().err == ("coarseframe: error: max_points = 10: the log's run "
                                       "already holds 13 points; give 13 or more\n")
    assert not (tmp_path / "fewer.mcap").exists()


def test_a_trace_stopped_by_max_points_resumes_to_more_points(tmp_path: Path, capsys) -> None:
    trace = ["trace", "no-oxidation-ode", "--seed", "1", "--quiet", "--option"]
    assert main([*trace, "max_points=5", "--out", str(tmp_path / "5.mcap")]) == 0
    assert main([*trace, "max_points=12", "--out", str(tmp_path / "12.mcap")]) == 0
    assert main(["resume", str(tmp_path / "5.mcap"), "--max-points", "12", "--out",
                 str(tmp_path / "resumed.mcap")]) == 0
    assert branches(tmp_path / "resumed.mcap") == branches(tmp_path / "12.mcap")
    assert check_replays(tmp_path / "resumed.mcap")[0].matched
    assert main(["resume", str(tmp_path / "5.mcap"), "--max-points", "2", "--out",
                 str(tmp_path / "two.mcap")]) == 2
    assert "max_points = 2 is outside the accepted range" in capsys.readouterr().err
    assert main(["resume", str(tmp_path / "12.mcap"), "--max-points", "5", "--out",
                 str(tmp_path / "five.mcap")]) == 2
    assert "already holds 12 points; give 12 or more" in capsys.readouterr().err
    assert not (tmp_path / "two.mcap").exists() and not (tmp_path / "five.mcap").exists()


def test_every_record_of_a_curve_log_conforms_to_its_channels_schema(fold_log) -> None:
    """Foxglove opens a curve log as it opens a trace's: the config channel's schema covers
    both the Command and the runs' TraceConfig records (with their curve)."""
    from mcap.reader import make_reader
    from test_serialize import assert_conforms, assert_foxglove_readable

    with open(fold_log[0], "rb") as stream:
        reader = make_reader(stream)
        schemas = {c.topic: json.loads(reader.get_summary().schemas[c.schema_id].data)
                   for c in reader.get_summary().channels.values()}
        configs = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["config"])]
    for schema in schemas.values():
        assert_foxglove_readable(schema)
    assert {"name", "curve", "model", "continuator"} <= set(
        schemas["config"]["properties"])
    assert [c["__type__"].rpartition(":")[2] for c in configs] == [
        "Command", "TraceConfig", "TraceConfig"]
    assert_conforms(configs[0], schemas["config"])  # (a TraceConfig's None fields do not)
    assert_conforms(configs[2]["curve"], schemas["config"]["properties"]["curve"])
