"""Logs written by log format version 1 (the checked-in ``tests/data/format1-ode.mcap``) still
read, show, replay and resume: the guarantee a format bump must keep.

The fixture was written by coarseframe 0.1.0 (see ``tests/data/README.md``); it is never
regenerated, so these tests fail if a newer reader or codec cannot take an old log.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from coarseframe.cli import main
from coarseframe.log import read_log
from coarseframe.log.replay import as_recorded, check_replay, resume
from coarseframe.log.show import branch_from_log

FIXTURE = Path(__file__).parent / "data" / "format1-ode.mcap"
COUNTS = {"config": 1, "coarse_step": 408, "estimate": 38, "design": 17, "closed_loop": 153,
          "branch_point": 16, "special_point": 1, "stop": 1}
"""Records per topic, in today's names (format 1's ``fold`` topic is ``special_point``)."""


@pytest.fixture
def old_log(tmp_path: Path) -> Path:
    """A private copy, so no test can alter the checked-in file."""
    return Path(shutil.copy(FIXTURE, tmp_path / "format1.mcap"))


def test_the_fixture_is_a_format_1_log_read_whole(old_log: Path) -> None:
    run_log = read_log(old_log)
    assert run_log.format["format_version"] == "1"
    assert not run_log.truncated
    assert run_log.counts() == COUNTS
    branch = run_log.records("stop")[-1].branch
    assert len(branch.points) == 16 and branch.stop_reason == "max_points"
    assert len(branch.folds) == 1 and branch.folds[0].p == pytest.approx(26.020412504, rel=1e-9)
    assert branch_from_log(old_log) == branch


def test_show_prints_the_old_branch(old_log: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["show", str(old_log)]) == 0
    out, err = capsys.readouterr()
    assert "16 points, 1 fold; stopped: max_points" in out and err == ""
    assert main(["show", str(old_log), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["points"]) == 16


@pytest.mark.written_kernel
def test_replay_of_the_old_log_matches_every_record(old_log: Path) -> None:
    report = check_replay(old_log)
    assert report.matched, report.mismatches
    assert report.recorded == report.replayed == COUNTS


@pytest.mark.written_kernel
def test_resume_of_the_old_log_gives_its_branch(old_log: Path, tmp_path: Path) -> None:
    branch = read_log(old_log).records("stop")[-1].branch
    again = resume(old_log, tmp_path / "again.mcap")  # finished: nothing simulated
    assert as_recorded(again, branch) == branch
    # cut the old log in its data section, as a kill would: resuming simulates the rest
    data = old_log.read_bytes()
    summary_start = int.from_bytes(data[-37:][9:17], "little")
    half = tmp_path / "half.mcap"
    half.write_bytes(data[:summary_start // 2])
    with pytest.warns(UserWarning, match="truncated"):
        assert len(read_log(half).records("branch_point")) < 16
    assert main(["resume", str(half), "--out", str(tmp_path / "whole.mcap")]) == 0
    resumed = read_log(tmp_path / "whole.mcap").records("stop")[-1].branch
    assert as_recorded(resumed, branch) == branch  # format 1 did not record a fold's x_stderr
