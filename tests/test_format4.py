"""A log written by log format version 4 (``tests/data/format4-cubic.mcap``, checked in: a
``feedback`` trace of an exact model, through both folds) still reads, replays record for
record and resumes to its branch: format 5's options for exact models (``finish``,
``secant_memory``, ``slow_fallback``) read back at the values that redo what it did.

The fixture was written by coarseframe at log format 4 (see ``tests/data/README.md``) and is
never regenerated.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from coarseframe.log import read_log
from old_logs import FORMAT_13, assert_replays_every_record, assert_resumes_from_its_first_half

DATA = Path(__file__).parent / "data"


@pytest.fixture
def old_log(tmp_path: Path) -> Path:
    """A private copy, so no test can alter the checked-in file."""
    return Path(shutil.copy(DATA / "format4-cubic.mcap", tmp_path / "format4-cubic.mcap"))


def test_the_fixture_is_a_format_4_feedback_log(old_log: Path) -> None:
    run_log = read_log(old_log)
    assert run_log.format["format_version"] == "4" and not run_log.truncated
    branch = run_log.records("stop")[-1].branch
    assert (len(branch.points), branch.stop_reason, len(branch.folds)) == (14, "max_points", 2)


def test_the_configuration_names_the_format_4_feedback(old_log: Path) -> None:
    config = read_log(old_log).records("config")[0]
    assert config.continuator == "feedback"
    assert {key: config.continuator_params[key]
            for key in ("finish", "secant_memory", "slow_fallback")} == {
        "finish": 0.0, "secant_memory": 1, "slow_fallback": False}


@pytest.mark.written_kernel
def test_replay_matches_every_record(old_log: Path) -> None:
    assert_replays_every_record(old_log)


@pytest.mark.written_kernel
def test_resume_of_a_cut_log_gives_its_branch(old_log: Path, tmp_path: Path) -> None:
    assert_resumes_from_its_first_half(old_log, tmp_path)


def test_a_format_4_feedback_config_with_a_chosen_designer_reads_back_as_it_ran() -> None:
    """The old values go to the continuator and to a chosen ``pole-placement`` designer;
    options the config set itself stay; a newton config gets none of the feedback options."""
    from coarseframe import serialize
    from coarseframe.log.upgrade import record
    from coarseframe.run import Choice, TraceConfig

    chosen = TraceConfig(model="cubic", continuator="feedback", seed=1,
                         continuator_params={"finish": 0.5},
                         designer=Choice("pole-placement", {"poles": (0.5, 0.4)}))
    read = record(serialize.to_jsonable(chosen), 4)
    assert read["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "newton_fallback": False, "slow_first_step": False, "commensurate": False, "must_move_fallback": False, "turn_noise_chord": False, "slow_tolerance": 0.0, "stall_krylov": 0, "verify_points": False, "finish": 0.5, "secant_memory": 1,
                                          "slow_fallback": False, "slow_chord": False,
                                          "retry_along_tangent": False,
                                          "refuse_jumps": False, "detector_retries": False,
        "max_point_noise": 0.0, "reuse_point_linearizations": False,
        "noisy_lqr": False, "slow_retry_chord": False, "slow_finish": False}
    assert read["designer"]["params"] == {"poles": [0.5, 0.4], "slow_fallback": False}
    newton = serialize.to_jsonable(TraceConfig(model="cubic", continuator="newton", seed=1))
    assert record(newton, 4)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, 
        "turn_noise_chord": False, "slow_tolerance": 0.0, "verify_points": False, "slow_chord": False, "krylov": 0, "retry_along_tangent": False, "refuse_jumps": False,
        "detector_retries": False,
        "max_point_noise": 0.0, "reuse_point_linearizations": False,
        "refresh_diverged": True, "slow_retry_chord": False}
