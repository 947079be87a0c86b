"""Fault suite for files: bad output paths, existing and concurrently written logs, write
failures, damaged and hostile logs, a failing reference curve, Ctrl-C, and topics a reader
does not know. Each case ends with one clear line (or a warning), never a traceback, a hang
or silently lost data. Traces use the fast ODE model (the KMC only where a run must last)."""

from __future__ import annotations

import json
import os
import resource
import signal
import struct
import subprocess
import sys
import time
import tracemalloc
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import attrs
import numpy as np
import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.stream_reader import breakup_chunk
from mcap.records import Chunk, Message
from mcap.writer import Writer

from coarseframe import CoarseTimestepper, serialize
from coarseframe.cli import main
from coarseframe.errors import SimulatorError
from coarseframe.log import (
    DamagedLogWarning,
    LogError,
    LogWriteFailed,
    Recorder,
    TruncatedLogWarning,
    UnknownTopicWarning,
    read_log,
)
from coarseframe.log.format import FORMAT_RECORD, FORMAT_VERSION, PROFILE
from coarseframe.log.replay import check_replay, resume
from coarseframe.observe import Broadcast
from coarseframe_no_oxidation_ode import NoOxidationODE
from test_serialize import assert_foxglove_readable

COARSEFRAME = [sys.executable, "-m", "coarseframe"]
ODE = ["trace", "no-oxidation-ode", "--seed", "1", "--quiet"]


def one_line_error(err: str, *parts: str) -> None:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("coarseframe: error: "), err
    for part in parts:
        assert part in lines[0], (part, lines[0])


@pytest.fixture(scope="module")
def ode_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 25-point ODE trace's log (across both folds)."""
    path = tmp_path_factory.mktemp("faults") / "ode.mcap"
    assert main([*ODE, "--option", "max_points=25", "--out", str(path)]) == 0
    return path


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a command starts simulating (outputs are checked before that)."""
    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("a simulation started before the outputs were checked")

    monkeypatch.setattr(CoarseTimestepper, "__call__", refuse)


# -- output paths, checked before anything runs ------------------------------------------------
def _fifo(tmp: Path) -> Path:
    os.mkfifo(tmp / "pipe.mcap")
    return tmp / "pipe.mcap"


BAD_OUTPUTS: dict[str, tuple[Callable[[Path, Path], list[str]], str]] = {
    "json is a directory": (lambda t, log: ["--json", str(t)], "is a directory"),
    "json in a missing directory": (lambda t, log: ["--json", str(t / "no" / "b.json")],
                                    "does not exist"),
    "plot under /proc": (lambda t, log: ["--plot", "/proc/x.png"],
                         "cannot create files in directory '/proc'"),
    "eigenvalue plot is a directory": (lambda t, log: ["--plot-eigenvalues",
                                                       str(t / "d.png")], "is a directory"),
    "log is a device": (lambda t, log: ["--out", "/dev/null"], "not a regular file"),
    "log is a named pipe": (lambda t, log: ["--out", str(_fifo(t))], "not a regular file"),
    "log and json one file": (lambda t, log: ["--json", str(t / "x.mcap")],
                              "the same file as --out"),
    "two plots one file": (lambda t, log: ["--plot", str(t / "a.png"), "--plot-eigenvalues",
                                           str(t / "a.png")], "the same file as --plot"),
    "existing log": (lambda t, log: ["--out", str(log)], "refusing to overwrite it (--force"),
    "existing empty file": (lambda t, log: ["--out", str(t / "e.mcap")],
                            "the file exists (empty); refusing to overwrite it (--force"),
    "json over a log": (lambda t, log: ["--json", str(log)], "is an MCAP log, not a JSON"),
    "log over a figure, forced": (lambda t, log: ["--out", str(t / "f.png"), "--force"],
                                  "is a PNG image, not an MCAP log"),
}


@pytest.mark.parametrize("case", list(BAD_OUTPUTS))
def test_bad_trace_outputs_are_refused_before_the_run(
        case: str, ode_log: Path, tmp_path: Path, no_simulation: None,
        capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "d.png").mkdir()
    (tmp_path / "f.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    (tmp_path / "e.mcap").touch()
    make, message = BAD_OUTPUTS[case]
    extra = make(tmp_path, ode_log)
    out = [] if "--out" in extra else ["--out", str(tmp_path / "x.mcap")]
    before = ode_log.read_bytes()
    assert main([*ODE, *out, *extra]) == 2
    one_line_error(capsys.readouterr().err, message)
    assert ode_log.read_bytes() == before and not (tmp_path / "x.mcap").exists()
    assert (tmp_path / "f.png").read_bytes().endswith(b"not really")


def test_log_commands_and_point_check_their_outputs_first(
        ode_log: Path, tmp_path: Path, no_simulation: None,
        capsys: pytest.CaptureFixture[str]) -> None:
    copy = tmp_path / "copy.mcap"
    copy.write_bytes(ode_log.read_bytes())
    cases = [
        (["show", str(ode_log), "--plot", "/proc/x.png"], "cannot create files"),
        (["resume", str(ode_log), "--out", str(ode_log)], "the same file as the log"),
        (["resume", str(ode_log), "--out", str(copy)], "refusing to overwrite it"),
        (["resume", str(ode_log), "--out", str(tmp_path / "no" / "r.mcap")], "does not exist"),
        (["point", "no-oxidation-ode", "--from", "0.4657,3.985", "--to", "0.4920,3.9617",
          "--step", "0.025", "--plot", "/proc/fig3.png"], "cannot create files"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        one_line_error(capsys.readouterr().err, message)
    assert copy.read_bytes() == ode_log.read_bytes()


def test_force_replaces_an_existing_log_and_other_outputs_replace_their_own_kind(
        ode_log: Path, tmp_path: Path) -> None:
    out, data = tmp_path / "run.mcap", tmp_path / "branch.json"
    out.write_bytes(ode_log.read_bytes())
    data.write_text("{}")
    assert main([*ODE, "--option", "max_points=4", "--out", str(out), "--force",
                 "--json", str(data)]) == 0
    assert len(read_log(out).records("stop")[-1].branch.points) == 4
    assert len(json.loads(data.read_text())["points"]) == 4
    assert oct(data.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# -- one log, one writer -----------------------------------------------------------------------
def test_a_log_being_written_is_refused_even_with_force(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    path = tmp_path / "busy.mcap"
    with Recorder(path) as first:  # holds the write lock, as a running trace does
        with pytest.raises(LogError, match="being written by another run"):
            Recorder(path)
        assert main([*ODE, "--out", str(path), "--force"]) == 2
        one_line_error(capsys.readouterr().err, "being written by another run")
        assert first.written == 0 and not first.failed
    assert len(read_log(path)) == 0  # the first writer's log is intact


def test_two_traces_started_together_on_one_log_do_not_interleave(tmp_path: Path) -> None:
    path = tmp_path / "both.mcap"
    argv = [*COARSEFRAME, *ODE, "--option", "max_points=20", "--out", str(path)]
    runs = [subprocess.Popen(argv, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(run.wait(timeout=120), run.stderr.read()) for run in runs]  # type: ignore
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    (err,) = [err for code, err in results if code == 2]
    one_line_error(err, str(path))
    assert "being written by another run" in err or "refusing to overwrite" in err
    run_log = read_log(path)  # no warning: one whole, closed log
    assert not run_log.truncated and len(run_log.records("stop")[-1].branch.points) == 20


# -- write failures ----------------------------------------------------------------------------
def _file_size_limit(limit: int) -> Callable[[], None]:
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_a_file_size_limit_stops_the_run_with_one_line_saying_how_far_the_log_got(
        tmp_path: Path) -> None:
    path = tmp_path / "capped.mcap"
    run = subprocess.run([*COARSEFRAME, *ODE, "--out", str(path)], capture_output=True,
                         text=True, timeout=120, preexec_fn=_file_size_limit(60 * 1024))
    assert run.returncode == 1, run.stderr
    one_line_error(run.stderr, f"writing log {str(path)!r} failed: File too large (EFBIG)",
                   "the run stopped")
    held, announced = map(int, run.stderr.split(" holds ")[1].split(" branch")[0]
                          .split(" of the "))
    assert 10 < held <= announced <= held + 1
    with pytest.warns(TruncatedLogWarning):
        run_log = read_log(path)
    points = [r for r in run_log.records("branch_point") if r.accepted]
    assert len(points) == held
    # the data up to the failure is whole: resuming it gives the uninterrupted branch
    whole = tmp_path / "whole.mcap"
    assert main([*ODE, "--out", str(whole)]) == 0
    with pytest.warns(TruncatedLogWarning):
        resumed = resume(path, tmp_path / "resumed.mcap")
    assert resumed == read_log(whole).records("stop")[-1].branch


def test_a_recorder_told_to_stop_the_run_raises_through_the_observers(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    recorder = Recorder(tmp_path / "run.mcap", stop_run_on_failure=True)
    phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder], seed=1)
    phi([0.3], 3.0)

    def full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(LogWriteFailed, match="No space left on device .ENOSPC.") as info:
        phi.observers.notify("branch_point", phi([0.4], 3.0))  # Broadcast lets it through
    assert info.value.flushed == 0 and info.value.written == 3 and recorder.failed
    recorder.close()


# -- damaged logs ------------------------------------------------------------------------------
def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset, record length) of every chunk record of an MCAP file."""
    pos, found = 8, []
    while pos < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == Opcode.CHUNK:
            found.append((pos, length))
        if opcode == Opcode.FOOTER:
            break
        pos += 9 + length
    return found


def _sequences(data: bytes, offset: int) -> set[int]:
    chunk = Chunk.read(_stream(data[offset + 9:]))
    return {r.sequence for r in breakup_chunk(chunk) if isinstance(r, Message)}


def _stream(data: bytes) -> Any:
    import io

    from mcap.data_stream import ReadDataStream

    return ReadDataStream(io.BytesIO(data))


@pytest.mark.parametrize("where", ["payload", "length field"])
@pytest.mark.parametrize("chunk", ["chunk 3", "the largest chunk"])
def test_a_flipped_byte_in_a_chunk_loses_that_chunk_only(ode_log: Path, tmp_path: Path,
                                                         where: str, chunk: str) -> None:
    data = ode_log.read_bytes()
    intact = read_log(ode_log)
    assert len(intact.records("stop")[-1].branch.points) == 25
    chunks = _chunks(data)
    offset, length = chunks[2] if chunk == "chunk 3" else max(chunks, key=lambda c: c[1])
    lost = _sequences(data, offset)
    damaged = bytearray(data)
    damaged[offset + 9 + length // 2 if where == "payload" else offset + 3] ^= 0x40
    path = tmp_path / "flipped.mcap"
    path.write_bytes(damaged)
    started = time.perf_counter()
    with pytest.warns(DamagedLogWarning) as caught:
        run_log = read_log(path)
    assert time.perf_counter() - started < 5
    assert [(e.sequence, e.topic, e.record) for e in run_log.entries] == [
        (e.sequence, e.topic, e.record) for e in intact.entries if e.sequence not in lost]
    (message,) = [str(w.message) for w in caught]
    assert f"bytes {offset}-" in message
    assert (f"records #{min(lost)}-#{max(lost)} lost" if len(lost) > 1
            else f"record #{min(lost)} lost") in message
    assert lost == set(range(min(lost), max(lost) + 1))
    assert run_log.truncated and len(run_log.damage) == 1


def test_show_of_a_damaged_log_warns_and_shows_the_rest(ode_log: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    data = bytearray(ode_log.read_bytes())
    offset, length = _chunks(bytes(data))[2]
    data[offset + 9 + length // 2] ^= 0x01
    path = tmp_path / "flipped.mcap"
    path.write_bytes(data)
    assert main(["show", str(path)]) == 0
    out, err = capsys.readouterr()
    assert "25 points" in out  # the stop record sits in an intact chunk
    assert err.count("coarseframe: warning: ") == 1 and "is damaged: skipped bytes" in err


# -- hostile logs ------------------------------------------------------------------------------
def _log_with(path: Path, data: bytes, *, topic: str = "stop", tail: bytes = b"") -> Path:
    """A coarseframe log with one message ``data`` on ``topic``, then the bytes ``tail``."""
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile=PROFILE, library="test")
        writer.add_metadata(FORMAT_RECORD, {"format_version": str(FORMAT_VERSION)})
        schema = writer.register_schema("s", "jsonschema", b'{"type": "object"}')
        channel = writer.register_channel(topic, "json", schema)
        writer.add_message(channel, log_time=1, data=data, publish_time=1, sequence=1)
        writer.finish()
    if tail:
        body = path.read_bytes()
        summary_start = int.from_bytes(body[-37:][9:17], "little")
        path.write_bytes(body[:summary_start] + tail)
    return path


HOSTILE: dict[str, tuple[Callable[[Path], Path], str | None]] = {
    "deep nesting": (lambda p: _log_with(p, b"[" * 200_000 + b"]" * 200_000),
                     "nested more than 100 deep"),
    "deep objects": (lambda p: _log_with(p, b'{"a":' * 50_000 + b"1" + b"}" * 50_000),
                     "nested more than 100 deep"),
    "huge integer": (lambda p: _log_with(p, b'{"p": ' + b"9" * 200_000 + b"}"),
                     "an integer of 200000 digits"),
    "huge float": (lambda p: _log_with(p, b'{"p": 1.' + b"5" * 200_000 + b"}"),
                   "a number of 200002 characters"),
    "huge array shape": (lambda p: _log_with(p, b'{"__ndarray__": "float64", "shape": [0, '
                                             + b"9" * 40 + b'], "data": []}'),
                         "is not a numpy shape"),
    "huge record length": (lambda p: _log_with(p, b"{}", tail=struct.pack(
        "<BQ", Opcode.CHUNK, 2**62) + b"\0" * 64), None),
    "chunk claiming a terabyte": (lambda p: _log_with(p, b"{}", tail=struct.pack(
        "<BQQQQII", Opcode.CHUNK, 40 + 4 + 16, 0, 0, 2**40, 0, 4) + b"zstd"
        + struct.pack("<Q", 16) + b"\0" * 16), None),
    "named pipe": (lambda p: (os.mkfifo(p), p)[1], r"it is a named pipe \(FIFO\)"),
    "/dev/zero": (lambda p: Path("/dev/zero"), "it is a character device"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_logs_meet_one_line_errors_in_bounded_time_and_memory(case: str,
                                                                      tmp_path: Path) -> None:
    make, message = HOSTILE[case]
    path = make(tmp_path / "hostile.mcap")
    tracemalloc.start()
    started = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if message is None:  # the intact part is read, the rest reported
                assert read_log(path).records("stop") == ({},)
            else:
                with pytest.raises(LogError, match=message) as info:
                    read_log(path)
                assert str(path) in str(info.value) and "\n" not in str(info.value)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - started < 5
    assert peak < 20 * 2**20, f"{peak / 2**20:.0f} MiB"
    if message is None:
        assert len(caught) == 1 and issubclass(caught[0].category, TruncatedLogWarning)


def test_show_on_a_named_pipe_does_not_block(tmp_path: Path) -> None:
    pipe = tmp_path / "pipe.mcap"
    os.mkfifo(pipe)
    run = subprocess.run([*COARSEFRAME, "show", str(pipe)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2
    one_line_error(run.stderr, "is a named pipe (FIFO), not a regular file")


# -- the reference curve of --plot -------------------------------------------------------------
def test_a_failing_reference_curve_leaves_the_trace_and_its_figure(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
        ) -> None:
    import coarseframe.run

    def fails(*args: Any) -> None:
        raise SimulatorError("the reference model diverged")

    monkeypatch.setattr(coarseframe.run, "reference_branch", fails)
    figure = tmp_path / "diagram.png"
    # -v: no once-per-message filter, which would hide the record from one of pytest's handlers
    assert main(["-v", *ODE, "--option", "max_points=6", "--out", str(tmp_path / "r.mcap"),
                 "--plot", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    warned = [r.getMessage() for r in caplog.records if r.name == "coarseframe.run"]
    assert len(warned) == 1 and "the reference model diverged" in warned[0]
    caplog.clear()

    real = coarseframe.run.run_trace  # half-works: the reference stops after 3 points

    def partial(branch: Any, model: Any, registry: Any) -> Any:
        whole = real(coarseframe.run.TraceConfig(
            model="no-oxidation-ode", seed=0, continuator="newton",
            continuator_params={"p_range": (2, 30), "max_points": 8}), registry=registry)
        return attrs.evolve(whole, points=whole.points[:3], special_points=[],
                            stop_reason="step_underflow")

    monkeypatch.setattr(coarseframe.run, "reference_branch", partial)
    figure.unlink()
    assert main(["-v", "show", str(tmp_path / "r.mcap"), "--plot", str(figure)]) == 0
    assert figure.exists()
    warned = [r.getMessage() for r in caplog.records if r.name == "coarseframe.run"]
    assert len(warned) == 1 and "partial" in warned[0] and "step_underflow" in warned[0]


# -- Ctrl-C ------------------------------------------------------------------------------------
def test_ctrl_c_prints_one_line_and_closes_the_log(tmp_path: Path) -> None:
    """SIGINT to the CLI process (what it prints and does with the log; the workers' share
    of a terminal's Ctrl-C is the executor's). The simulation runs in worker processes: a
    SIGINT landing inside the numba KMC kernel in the main process has been seen to crash it
    (SIGSEGV, about 1 run in 8, serial executor)."""
    path = tmp_path / "interrupted.mcap"
    argv = [*COARSEFRAME, "trace", "no-oxidation-kmc", "--set", "sites=100000", "--set",
            "realizations=20", "--seed", "1", "--executor", "processes", "--quiet",
            "--out", str(path)]
    env = {**os.environ, "PYTHONFAULTHANDLER": "1"}  # a crash shows where
    with subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env) as run:
        deadline, seen, unreadable = time.monotonic() + 120, 0, 0
        while time.monotonic() < deadline and run.poll() is None and seen < 3:
            time.sleep(0.2)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    seen = sum(r.accepted for r in read_log(path).records("branch_point"))
                except LogError:
                    unreadable += 1
        assert run.poll() is None, (f"the trace must still be running ({seen} points seen, "
                                    f"{unreadable} unreadable reads)")
        run.send_signal(signal.SIGINT)
        err = run.stderr.read()  # type: ignore[union-attr]
        assert run.wait(timeout=30) == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"coarseframe: interrupted; log {path} holds ")
    run_log = read_log(path)  # closed cleanly: summary and footer, no truncation warning
    assert not run_log.truncated and not run_log.records("stop")
    held = int(lines[0].split(" holds ")[1].split(" of")[0])
    assert held == sum(r.accepted for r in run_log.records("branch_point")) >= 3


# -- open topics -------------------------------------------------------------------------------
@attrs.frozen
class PluginStats:
    """What a plugin's observer records about the run on its own topic."""

    coarse_steps: int
    last_p: float
    means: tuple[float, ...]


class StatsObserver:
    """A plugin-like observer announcing records on its own topics to the run's recorder."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder
        self.steps = 0
        recorder.register_topic("my_plugin.raw", {"type": "object", "properties": {
            "steps": {"type": "integer"}}})

    def notify(self, topic: str, record: Any) -> None:
        if topic == "coarse_step":
            self.steps += 1
            if self.steps % 50 == 0:
                self.recorder.notify("my_plugin.stats", PluginStats(
                    self.steps, record.p, tuple(float(v) for v in record.mean)))
                self.recorder.notify("my_plugin.raw", {"steps": self.steps})


def test_a_plugin_topic_is_logged_and_readers_without_its_class_still_read_the_log(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from coarseframe.run import TraceConfig, run_trace

    path = tmp_path / "plugin.mcap"
    config = TraceConfig(model="no-oxidation-ode", continuator_params={"max_points": 20},
                         seed=1)  # enough coarse steps for several stats records (one per 50)
    with Recorder(path) as recorder:
        branch = run_trace(config, observers=[recorder, StatsObserver(recorder)])
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    schemas = {c.topic: json.loads(summary.schemas[c.schema_id].data)
               for c in summary.channels.values()}
    assert schemas["my_plugin.raw"]["properties"] == {"steps": {"type": "integer"}}
    assert {"coarse_steps", "last_p", "means"} <= set(schemas["my_plugin.stats"]["properties"])
    for schema in schemas.values():
        assert_foxglove_readable(schema)

    # this test module is not an allowed module: the reader cannot decode PluginStats
    with pytest.warns(UnknownTopicWarning) as caught:
        run_log = read_log(path)
    (warning,) = caught  # one warning, for the one undecodable topic, however many records
    stats = run_log.records("my_plugin.stats")
    assert "'my_plugin.stats'" in str(warning.message) and len(stats) > 2
    assert all(isinstance(r, dict) and r["__type__"].endswith(":PluginStats") for r in stats)
    assert run_log.records("my_plugin.raw")[0] == {"steps": 50}  # plain dicts decode
    assert run_log.topics[-2:] == ("my_plugin.stats", "my_plugin.raw")
    assert run_log.records("stop")[-1].branch == branch

    with pytest.warns(UnknownTopicWarning):
        report = check_replay(path)
    assert report.matched and "my_plugin.stats" not in report.recorded
    with pytest.warns(UnknownTopicWarning):
        assert resume(path, tmp_path / "resumed.mcap") == branch
    assert main(["show", str(path)]) == 0
    err = capsys.readouterr().err
    assert err.count("coarseframe: warning:") == 1 and "my_plugin.stats" in err


def test_a_reader_that_knows_the_class_decodes_the_plugin_topic(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(serialize, "_allowed", set(serialize._allowed))
    monkeypatch.setattr(serialize, "_classes", dict(serialize._classes))
    path = tmp_path / "plugin.mcap"
    record = PluginStats(3, 2.5, (0.25, 0.5))
    with Recorder(path) as recorder:
        recorder.notify("my_plugin.stats", record)
    serialize.allow_module(__name__)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_log(path).records("my_plugin.stats") == (record,)


def test_topic_names_are_checked_where_they_enter(tmp_path: Path) -> None:
    Broadcast().notify("my_plugin.stats", {})  # any well-formed name
    with pytest.raises(ValueError, match="'My Topic' is not a valid topic name"):
        Broadcast().notify("My Topic", {})
    recorder = Recorder(tmp_path / "run.mcap")
    for topic, schema, message in [
            ("Bad Name", {"type": "object"}, "not a valid topic name"),
            ("my_plugin.x", {"type": "array"}, "must be a JSON Schema of an object"),
            ("my_plugin.x", {"type": "object", "default": np.nan}, "is not JSON")]:
        with pytest.raises(LogError, match=message):
            recorder.register_topic(topic, schema)
    recorder.notify("my_plugin.x", {"a": 1})
    with pytest.raises(LogError, match="already has a channel"):
        recorder.register_topic("my_plugin.x", {"type": "object"})
    recorder.close()
    assert read_log(tmp_path / "run.mcap").records("my_plugin.x") == ({"a": 1},)
