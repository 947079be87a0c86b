"""MCAP run logs: records read back equal the live ones, crash safety, clear errors."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from coarseframe import CoarseTimestepper, InputError, Observer
from coarseframe.log import (
    LogError,
    Recorder,
    RunLog,
    TruncatedLogWarning,
    read_log,
    topic_schema,
)
from coarseframe.log.format import FORMAT_RECORD, FORMAT_VERSION, PROFILE
from coarseframe.observe import Collect
from coarseframe.results import CoarseStep
from coarseframe_no_oxidation_kmc import NoOxidationKMC
from coarseframe_no_oxidation_ode import NoOxidationODE


def workload(phi: CoarseTimestepper, steps: int | None = None) -> Iterator[int]:
    """Coarse steps along the ODE's branch region; every 4th one is announced as a branch
    point (which makes a recorder flush). Yields after each branch point."""
    k = 0
    while steps is None or k < steps:
        step = phi([0.2 + 0.6 * (k % 97) / 97], 3.0 + 0.01 * (k % 13))
        k += 1
        if k % 4 == 0:
            phi.observers.notify("branch_point", step)
            yield k


def child(path: str) -> None:
    """Body of the process the kill test kills: prints how many records are on disk."""
    with Recorder(path, chunk_size=2048) as recorder:
        phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder], seed=1)
        print("ready", recorder.flushed, flush=True)
        for _ in workload(phi):
            print(recorder.flushed, flush=True)


def entries(run_log: RunLog) -> list[tuple[str, Any]]:
    return [(entry.topic, entry.record) for entry in run_log.entries]


def assert_well_ordered(run_log: RunLog) -> None:
    assert [e.sequence for e in run_log.entries] == list(range(1, len(run_log) + 1))
    times = [e.log_time for e in run_log.entries]
    assert times == sorted(times) and (not times or times[0] > 1.6e18), "wall-clock ns"


# -- round trips from real runs -----------------------------------------------------------------
def test_ode_run_reads_back_equal(tmp_path: Path) -> None:
    keep = Collect()
    path = tmp_path / "ode.mcap"
    with Recorder(path) as recorder:
        phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder, keep], seed=1)
        for _ in workload(phi, steps=30):
            pass
        phi.observers.notify("stop", phi([0.5], 3.96))
    run_log = read_log(path)
    assert not run_log.truncated
    assert entries(run_log) == keep.records
    assert len(run_log.records("coarse_step")) == 31 and len(run_log.records("branch_point")) == 7
    assert run_log.topics == ("coarse_step", "branch_point", "stop")
    assert run_log.counts() == {"coarse_step": 31, "branch_point": 7, "stop": 1}
    assert run_log.format["format_version"] == str(FORMAT_VERSION)
    assert run_log.library.startswith("coarseframe ")
    assert_well_ordered(run_log)
    assert recorder.written == recorder.flushed == 39 and recorder.closed


def test_ctrl_c_in_the_middle_of_a_record_is_raised_once_the_record_is_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """SIGINT arriving while the MCAP writer is inside a record (a KeyboardInterrupt there
    would leave half a record before the footer close() writes, the log unreadable from
    it): the record is written whole, the KeyboardInterrupt comes after, and the log closes
    clean with the record in it."""
    path = tmp_path / "interrupted.mcap"
    step = CoarseTimestepper(NoOxidationODE(), seed=1)([0.5], 3.96)
    with Recorder(path) as recorder:
        writer = recorder._writer
        add = writer.add_message

        def interrupted(*args: Any, **kwargs: Any) -> None:
            signal.raise_signal(signal.SIGINT)  # Python would raise it at its next check
            add(*args, **kwargs)

        monkeypatch.setattr(writer, "add_message", interrupted)
        with pytest.raises(KeyboardInterrupt):
            recorder.notify("stop", step)
        monkeypatch.setattr(writer, "add_message", add)
    run_log = read_log(path)
    assert not run_log.truncated and run_log.counts() == {"stop": 1}
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_kmc_run_reads_back_equal(tmp_path: Path) -> None:
    path = tmp_path / "kmc.mcap"
    with Recorder(path) as recorder:
        model = NoOxidationKMC(sites=2000, realizations=8)
        with CoarseTimestepper(model, observers=[recorder], seed=1) as phi:
            live = [phi([theta], 3.9617) for theta in (0.3, 0.4657, 0.492, 0.9)]
    run_log = read_log(path)
    back = run_log.records("coarse_step")
    assert back == tuple(live)
    assert all(type(step) is CoarseStep for step in back)
    assert back[0].samples.shape == (8, 1) and np.all(back[0].stderr > 0)
    assert back[1].seed == live[1].seed and back[1].seed.spawn_key == (1,)


def test_channels_are_json_with_json_schemas_foxglove_can_open(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path) as recorder:
        phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder], seed=1)
        for _ in workload(phi, steps=8):
            pass
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == PROFILE
        (fmt,) = [m for m in reader.iter_metadata() if m.name == FORMAT_RECORD]
        assert fmt.metadata["format_version"] == str(FORMAT_VERSION)
        summary = reader.get_summary()
        assert summary is not None
        assert sorted(c.topic for c in summary.channels.values()) == ["branch_point",
                                                                        "coarse_step"]
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert schema.name == f"coarseframe.{channel.topic}"
            assert json.loads(schema.data) == topic_schema(channel.topic, [CoarseStep])
        assert summary.statistics is not None and summary.statistics.message_count == 10


def test_declared_topic_classes_shape_the_channel_schema(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path, topic_classes={"stop": [NoOxidationODE]}) as recorder:
        phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder], seed=1)
        phi.observers.notify("stop", phi([0.5], 3.0))
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    (schema,) = [s for s in summary.schemas.values() if s.name == "coarseframe.stop"]
    assert {"alpha", "kr", "mean", "seed"} <= set(json.loads(schema.data)["properties"])


# -- crash safety -------------------------------------------------------------------------------
def test_records_are_on_disk_after_every_flush_topic(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path, flush_interval=1e6) as recorder:
        phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder], seed=1)
        live = [phi([0.3], 3.0) for _ in range(3)]
        assert recorder.written == 3 and recorder.flushed == 0
        recorder.flush()
        assert recorder.flushed == 3
        with pytest.warns(TruncatedLogWarning):
            assert entries(read_log(path)) == [("coarse_step", step) for step in live]
        for topic in ("branch_point", "special_point", "stop", "error", "config"):
            phi.observers.notify(topic, live[0])
            assert recorder.flushed == recorder.written
            with pytest.warns(TruncatedLogWarning, match="ends before its footer"):
                assert entries(read_log(path))[-1] == (topic, live[0])


def test_a_log_cut_anywhere_reads_back_a_prefix(tmp_path: Path) -> None:
    """Cut a finished log at every flush point and at many bytes in between: the reader
    returns the first records of the run, at least all that were flushed, with a warning."""
    path = tmp_path / "run.mcap"
    keep = Collect()
    flush_points = []
    with Recorder(path, chunk_size=1024, flush_interval=1e6) as recorder:
        phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder, keep], seed=1)
        flush_points.append((path.stat().st_size, recorder.flushed))
        for _ in workload(phi, steps=40):
            flush_points.append((path.stat().st_size, recorder.flushed))
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    first = flush_points[0][0]
    closing_magic = len(data) - 8  # a file cut inside it has its footer: it was closed
    sizes = {size for size, _ in flush_points} | set(range(first, closing_magic, 61))
    for size in sorted(sizes):
        cut.write_bytes(data[:size])
        with pytest.warns(TruncatedLogWarning, match="truncated"):
            run_log = read_log(cut)
        flushed = max(n for s, n in flush_points if s <= size)
        assert len(run_log) >= flushed, f"cut at {size} lost flushed records"
        assert entries(run_log) == keep.records[:len(run_log)]
        assert run_log.truncated
    for size in range(1, first, 7):
        cut.write_bytes(data[:size])
        with pytest.raises(LogError, match="header|format record|not an MCAP"):
            read_log(cut)
    cut.write_bytes(data[:closing_magic + 4])
    assert entries(read_log(cut)) == keep.records


def test_killed_runs_leave_readable_logs_holding_every_flushed_record(tmp_path: Path) -> None:
    """SIGKILL a recording process at random moments (fixed RNG): the log holds at least the
    records the child had reported flushed, and they are the run's first records, exactly."""
    rng = np.random.default_rng(20240607)
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
            "import test_log; test_log.child(sys.argv[1])")
    recovered = []
    for kill, delay in enumerate(rng.uniform(0.0, 1.2, size=6)):
        path = tmp_path / f"killed{kill}.mcap"
        with subprocess.Popen([sys.executable, "-c", code, str(path)],
                              stdout=subprocess.PIPE, text=True) as proc:
            assert proc.stdout is not None
            ready = proc.stdout.readline().split()
            assert ready[0] == "ready", ready
            time.sleep(delay)
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            printed = proc.stdout.read().split()
        assert proc.returncode == -signal.SIGKILL, "the child must still have been running"
        flushed = max([int(ready[1]), *map(int, printed)])
        with pytest.warns(TruncatedLogWarning):
            run_log = read_log(path)
        assert len(run_log) >= flushed
        assert_well_ordered(run_log)
        recovered.append((run_log, flushed))
    keep = Collect()
    phi = CoarseTimestepper(NoOxidationODE(), observers=[keep], seed=1)
    longest = max(len(run_log) for run_log, _ in recovered)
    for _ in workload(phi, steps=longest):
        pass
    for run_log, _ in recovered:
        assert entries(run_log) == keep.records[:len(run_log)]
    assert max(flushed for _, flushed in recovered) > 20, "kills must land mid-run"


# -- files that are not (readable) logs of ours ---------------------------------------------
def _foreign_mcap(path: Path, *, profile: str, topic: str, metadata: dict[str, str] | None = None,
                  data: bytes = b"{}", encoding: str = "json") -> Path:
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile=profile, library="somebody else")
        if metadata is not None:
            writer.add_metadata(FORMAT_RECORD, metadata)
        schema = writer.register_schema("thing", "jsonschema", b'{"type": "object"}')
        channel = writer.register_channel(topic, encoding, schema)
        writer.add_message(channel, log_time=1, data=data, publish_time=1, sequence=1)
        writer.finish()
    return path


_OURS = {"format_version": str(FORMAT_VERSION)}


@pytest.mark.parametrize(("make", "message"), [
    (lambda p: p.write_bytes(b""), "is empty"),
    (lambda p: p.write_bytes(np.random.default_rng(5).bytes(4096)), "is not an MCAP file"),
    (lambda p: p.write_bytes(b"MC"), "is not an MCAP file"),
    (lambda p: _foreign_mcap(p, profile="", topic="/camera"), "not a coarseframe log.*profile"),
    (lambda p: _foreign_mcap(p, profile="ros2", topic="/tf"), "profile is 'ros2'"),
    (lambda p: _foreign_mcap(p, profile=PROFILE, topic="/Camera Feed", metadata=_OURS),
     "topic '/Camera Feed'.*not a coarseframe topic name"),
    (lambda p: _foreign_mcap(p, profile=PROFILE, topic="stop", metadata=_OURS,
                             encoding="cdr"), "encoded as 'cdr'"),
    (lambda p: _foreign_mcap(p, profile=PROFILE, topic="stop"),
     "messages before its format record"),
    (lambda p: _foreign_mcap(p, profile=PROFILE, topic="stop", metadata={"format_version": "99"}),
     "log format 99.*upgrade"),
    (lambda p: _foreign_mcap(p, profile=PROFILE, topic="stop", metadata={"x": "y"}),
     "malformed format record"),
    (lambda p: _foreign_mcap(p, profile=PROFILE, topic="stop", metadata=_OURS, data=b"{oops"),
     r"stop record #1: not valid JSON"),
    (lambda p: _foreign_mcap(p, profile=PROFILE, topic="stop", metadata=_OURS,
                             data=b'{"__type__": "os:system"}'), "not from an allowed module"),
    (lambda p: p.mkdir(), "cannot read log"),
], ids=["empty", "random-bytes", "short", "foreign-mcap", "ros2-mcap", "foreign-topic",
        "foreign-encoding", "no-format-record", "newer-format", "bad-format-record",
        "bad-json", "disallowed-class", "directory"])
def test_files_that_are_not_our_logs_give_clear_errors(tmp_path: Path, make: Any,
                                                       message: str) -> None:
    path = tmp_path / "input.mcap"
    make(path)
    with pytest.raises(LogError, match=message) as info:
        read_log(path)
    assert str(path) in str(info.value) and isinstance(info.value, InputError)


def test_a_missing_file_gives_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="cannot read log .*No such file"):
        read_log(tmp_path / "nope.mcap")


def test_an_empty_closed_log_has_no_records(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    Recorder(path).close()
    run_log = read_log(path)
    assert len(run_log) == 0 and run_log.topics == ()
    assert run_log.records("points") == ()  # a topic it does not hold: none
    with pytest.raises(InputError, match="'Points!' is not a valid topic name"):
        run_log.records("Points!")


# -- the recorder never steers ----------------------------------------------------------------
def test_recorder_is_an_observer_and_skips_what_it_cannot_encode(tmp_path: Path,
                                                                 caplog: Any) -> None:
    path = tmp_path / "run.mcap"
    with Recorder(path) as recorder:
        assert isinstance(recorder, Observer)
        phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder], seed=1)
        first = phi([0.3], 3.0)
        with caplog.at_level(logging.ERROR, logger="coarseframe.log.recorder"):
            phi.observers.notify("estimate", {"bad": {1, 2}})
            recorder.notify("Not A Topic", first)
        assert "could not encode a estimate record" in caplog.text
        assert "'Not A Topic' is not a valid topic name" in caplog.text
        second = phi([0.4], 3.0)
    assert entries(read_log(path)) == [("coarse_step", first), ("coarse_step", second)]


def test_write_failures_are_logged_and_stop_recording_without_raising(
        tmp_path: Path, caplog: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "run.mcap"
    recorder = Recorder(path)
    phi = CoarseTimestepper(NoOxidationODE(), observers=[recorder], seed=1)
    first = phi([0.3], 3.0)
    phi.observers.notify("branch_point", first)

    def disk_gone(fd: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", disk_gone)
    with caplog.at_level(logging.WARNING, logger="coarseframe.log.recorder"):
        phi.observers.notify("branch_point", phi([0.4], 3.0))
        assert recorder.failed and recorder.flushed == 2
        later = phi([0.5], 3.0)  # the run goes on
        recorder.close()
    assert "failed; recording stopped" in caplog.text
    assert "stopped after a write failure: coarse_step record not written" in caplog.text
    assert "1 record(s) arrived after the log stopped" in caplog.text
    monkeypatch.undo()
    with pytest.warns(TruncatedLogWarning):
        back = entries(read_log(path))
    assert back[:2] == [("coarse_step", first), ("branch_point", first)]
    assert ("coarse_step", later) not in back


def test_closing_twice_and_notifying_after_close_are_harmless(tmp_path: Path,
                                                              caplog: Any) -> None:
    path = tmp_path / "run.mcap"
    recorder = Recorder(path)
    recorder.close()
    recorder.close()
    with caplog.at_level(logging.WARNING, logger="coarseframe.log.recorder"):
        recorder.notify("stop", CoarseTimestepper(NoOxidationODE(), seed=1)([0.5], 3.0))
    assert "is closed: stop record not written" in caplog.text
    assert len(read_log(path)) == 0


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"topic_classes": {"Points!": [CoarseStep]}}, "not a valid topic name"),
    ({"topic_classes": {"stop": [dict]}}, "must list attrs classes"),
    ({"chunk_size": 0}, "chunk_size"),
    ({"flush_interval": -1.0}, "flush_interval"),
])
def test_bad_recorder_settings_are_input_errors(tmp_path: Path, kwargs: dict[str, Any],
                                                message: str) -> None:
    with pytest.raises(InputError, match=message):
        Recorder(tmp_path / "run.mcap", **kwargs)


def test_an_unwritable_log_path_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="cannot create log file"):
        Recorder(tmp_path / "missing-dir" / "run.mcap")
    if Path("/dev/full").exists():
        with pytest.raises(LogError, match="cannot write log file"):
            Recorder("/dev/full")


