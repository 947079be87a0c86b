"""Checks that a log of an older format replays and resumes as it ran (tests/test_format*.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from coarseframe.log import read_log
from coarseframe.log.replay import as_recorded, check_replay, resume

FORMAT_15 = {"project_bounds": False, "floor_within_bounds": False, "end_within_noise": False,
             "edge_of_box": False, "jump_counted": False}
"""The continuation options a trace config of format 15 or older reads back with."""

FORMAT_15_ESTIMATOR = {"at_bounds": False, "within_bounds": False}
"""The finite-difference and slow-subspace options it reads back with."""

FORMAT_15_DETECTOR = {"single_events": False}
"""The fold, Hopf and flip detectors' option it reads back with."""

FORMAT_13 = {"turn_between_tangents": False, "keep_step_length": False, "inner_points": False,
             "bounded_end": False, "slow_points_on_floor": False, **FORMAT_15}
"""The continuation options a trace config of format 13 or older reads back with."""

FORMAT_13_ESTIMATOR = {"far_side": False, **FORMAT_15_ESTIMATOR}
"""The finite-difference and slow-subspace options it reads back with."""

FORMAT_14_DETECTOR = {"separate": False, **FORMAT_15_DETECTOR}
"""The fold, Hopf and flip detectors' option a config of format 14 or older reads back with."""

FORMAT_13_FOLD = {"across_undecided": False, **FORMAT_14_DETECTOR}
"""The fold detector's options a config of format 13 or older reads back with."""


def assert_replays_every_record(old_log: Path) -> None:
    """Replaying the log redoes every record it holds, and no other."""
    report = check_replay(old_log)
    assert report.matched, report.mismatches
    assert report.recorded == report.replayed


def assert_resumes_from_its_first_half(old_log: Path, tmp_path: Path) -> None:
    """The log cut in the middle of its chunks resumes to the branch the whole log holds
    (but for what the old format could not record, realization-runs)."""
    branch = read_log(old_log).records("stop")[-1].branch
    data = old_log.read_bytes()
    summary_start = int.from_bytes(data[-37:][9:17], "little")
    half = tmp_path / "half.mcap"
    half.write_bytes(data[:summary_start // 2])
    with pytest.warns(UserWarning, match="truncated"):
        cut = read_log(half)
    assert as_recorded(resume(cut, tmp_path / "whole.mcap"), branch) == branch
