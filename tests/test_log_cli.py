"""`coarseframe show`, `replay` and `resume` on logs written by `coarseframe trace`, and on
files that are not (whole) trace logs: one-line errors or warnings, never a traceback."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from coarseframe import serialize
import pytest
from mcap.writer import Writer

from coarseframe.cli import main
from coarseframe.log import Recorder, read_log
from coarseframe.results import Branch, CoarseStep, Seed

TRACE = ["trace", "no-oxidation-kmc", "--set", "sites=20000", "--set", "realizations=20",
         "--seed", "1", "--executor", "serial", "--option", "max_points=8", "--quiet"]


@pytest.fixture(scope="module")
def trace_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    path = tmp_path_factory.mktemp("cli") / "run.mcap"
    assert main([*TRACE, "--out", str(path)]) == 0
    return path


def recorded_branch(path: Path) -> Branch:
    return read_log(path).records("stop")[-1].branch


def as_json(branch: Branch) -> object:
    return json.loads(json.dumps(serialize.to_plain(branch)))


def cut(source: Path, target: Path, fraction: float) -> Path:
    """The first ``fraction`` of the log's data section (what a crash leaves: the summary
    at the end of a finished file can be most of a small, compressed log)."""
    data = source.read_bytes()
    # the file ends with the footer record (opcode, length, summary_start, ...) and the magic
    footer = data[-37:]
    summary_start = int.from_bytes(footer[9:17], "little")
    target.write_bytes(data[:int(summary_start * fraction)])
    return target


def test_show_prints_the_branch_as_text_json_and_a_figure(
        trace_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    branch = recorded_branch(trace_log)
    assert main(["show", str(trace_log)]) == 0
    text = capsys.readouterr().out
    assert f"{len(branch.points)} points" in text and f"stopped: {branch.stop_reason}" in text
    assert len([line for line in text.splitlines() if line.strip()[:1].isdigit()]) == len(
        branch.points)
    assert main(["show", str(trace_log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == as_json(branch)
    figure = tmp_path / "branch.png"
    assert main(["show", str(trace_log), "--plot", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_show_an_observable_of_the_state(trace_log: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    branch = recorded_branch(trace_log)
    assert main(["show", str(trace_log), "--observable", "norm"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].split()[:3] == ["#", "kr", "norm"]
    assert lines[2].split()[4] == f"{abs(branch.points[0].x[0]):.6g}"  # "#  kr ± e  norm ± e"
    assert main(["show", str(trace_log), "--observable", "phi"]) == 2
    assert "observable 'phi': give a variable (variables: theta)" in capsys.readouterr().err


def test_replay_says_the_decisions_match(trace_log: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(trace_log)]) == 0
    text = capsys.readouterr().out
    assert "decisions match the log: every record identical" in text
    assert main(["replay", str(trace_log), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["matched"] and not report["mismatches"]
    assert report["recorded"] == report["replayed"] == read_log(trace_log).counts()
    assert report["branch"] == as_json(recorded_branch(trace_log))


def test_a_cut_log_is_shown_with_warnings_and_resumes_to_the_whole_branch(
        trace_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    branch = recorded_branch(trace_log)
    half = cut(trace_log, tmp_path / "half.mcap", 0.5)
    assert main(["show", str(half)]) == 0
    out, err = capsys.readouterr()
    assert "interrupted before its stop" in out
    warnings = err.splitlines()
    assert len(warnings) == 2 and all(w.startswith("coarseframe: warning: ") for w in warnings)
    assert "is truncated" in warnings[0] and "coarseframe resume" in warnings[1]

    assert main(["replay", str(half)]) == 2
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith("coarseframe: error: the log ends after")

    resumed = tmp_path / "resumed.mcap"
    assert main(["resume", str(half), "--out", str(resumed), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == as_json(branch)
    assert f"the whole run is in {resumed}" in err
    assert read_log(resumed).records("stop")[-1].branch == branch

    monkeypatch.chdir(tmp_path)
    assert main(["resume", str(half)]) == 0
    assert "half-resumed.mcap: " in capsys.readouterr().out
    assert recorded_branch(tmp_path / "half-resumed.mcap") == branch


def _foreign(path: Path) -> None:
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="somebody else")
        schema = writer.register_schema("thing", "jsonschema", b'{"type": "object"}')
        channel = writer.register_channel("/chatter", "json", schema)
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()


def _steps_only(path: Path) -> None:
    with Recorder(path) as recorder:
        recorder.notify("coarse_step", CoarseStep(x=[0.5], p=3.0, horizon=0.5, mean=[0.5],
                                                  stderr=[0.0], samples=[[0.5]],
                                                  seed=Seed(1, (0,))))


BAD_FILES = {
    "missing": (lambda path: None, "cannot read log"),
    "directory": (lambda path: path.mkdir(), "cannot read log"),
    "empty": (lambda path: path.write_bytes(b""), "is empty"),
    "random bytes": (lambda path: path.write_bytes(np.random.default_rng(5).bytes(4096)),
                     "is not an MCAP file"),
    "foreign MCAP": (_foreign, "not a coarseframe log: its profile is 'ros2'"),
    "cut in its header": (None, "has no readable MCAP header"),
    "not a trace": (_steps_only, "holds no trace configuration"),
}


@pytest.mark.parametrize("command", ["show", "replay", "resume"])
@pytest.mark.parametrize("kind", list(BAD_FILES))
def test_bad_files_give_one_line_errors(kind: str, command: str, trace_log: Path,
                                        tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    make, message = BAD_FILES[kind]
    path = tmp_path / "bad.mcap"
    if make is None:
        path.write_bytes(trace_log.read_bytes()[:20])
    else:
        make(path)
    out_file = tmp_path / "out.mcap"
    assert main([command, str(path), *(["--out", str(out_file)] if command == "resume"
                                       else [])]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err
    assert len(err.splitlines()) == 1 and err.startswith("coarseframe: error: ")
    assert message in err and str(path) in err
    assert not out_file.exists()
