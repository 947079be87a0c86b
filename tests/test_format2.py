"""Logs written by log format version 2 (``tests/data/format2-*.mcap``, checked in) still read,
replay record for record and resume to their branch: every algorithm change since must be a
recorded option whose format-2 value redoes what those runs did.

The fixtures were written by coarseframe at log format 2 (see ``tests/data/README.md``) and
are never regenerated.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from coarseframe.log import read_log
from coarseframe.log.format import FORMAT_VERSION
from old_logs import FORMAT_13, FORMAT_13_ESTIMATOR, FORMAT_15, FORMAT_15_DETECTOR, FORMAT_15_ESTIMATOR, FORMAT_13_FOLD, FORMAT_14_DETECTOR, assert_replays_every_record, assert_resumes_from_its_first_half

DATA = Path(__file__).parent / "data"
FIXTURES = {"format2-ode.mcap": (16, "max_points"), "format2-kmc.mcap": (10, "step_underflow")}


@pytest.fixture(params=sorted(FIXTURES))
def old_log(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """A private copy, so no test can alter the checked-in file."""
    return Path(shutil.copy(DATA / request.param, tmp_path / request.param))


def test_the_fixture_is_a_format_2_log(old_log: Path) -> None:
    run_log = read_log(old_log)
    assert run_log.format["format_version"] == "2" and not run_log.truncated
    branch = run_log.records("stop")[-1].branch
    assert (len(branch.points), branch.stop_reason) == FIXTURES[old_log.name]


@pytest.mark.written_kernel
def test_replay_matches_every_record(old_log: Path) -> None:
    assert_replays_every_record(old_log)


@pytest.mark.written_kernel
def test_resume_of_a_cut_log_gives_its_branch(old_log: Path, tmp_path: Path) -> None:
    assert_resumes_from_its_first_half(old_log, tmp_path)


def test_the_configuration_names_the_estimator_default_of_format_2(old_log: Path) -> None:
    """Format 4 made central differences the default for stochastic models, format 6 capped
    their perturbation; a format-2 run used forward ones there (``one_sided = auto``),
    uncapped, and its configuration says so."""
    config = read_log(old_log).records("config")[0]
    assert config.estimator is not None and config.estimator.name == "finite-difference"
    assert config.estimator.params == {**FORMAT_13_ESTIMATOR, "one_sided": "auto",
                                       "grow_one_side": False, "max_step": 0.0}


def test_the_configuration_names_the_fold_detector_of_format_2(old_log: Path) -> None:
    """Format 5 made the fold detector report turns of p its tangents missed
    (``missed_turns``); a format-2 run did not, and its configuration says so."""
    config = read_log(old_log).records("config")[0]
    assert [d.name for d in config.detectors] == ["fold"]
    assert config.detectors[0].params == {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False, "two_sided": False, "missed_turns": False,
                                          "parity": False, "refine_by_points": False, "relinearize": False}


def test_a_format_4_config_names_the_default_detectors_with_their_old_options() -> None:
    """A format-4 trace that chose no detectors ran fold and hopf: read today, its config
    names both with the options that redo format 4 (the fold detector without missed_turns,
    crossings by det(A - I)); one it configured keeps its own."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "reaction-network",
              "continuator": "feedback", "detectors": None}
    choices = record(config, 4)["detectors"]
    assert [(c["name"], c["params"]) for c in choices] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False, "refine_by_points": False, "relinearize": False, "parity": False, "missed_turns": False}),
        ("hopf", {**FORMAT_14_DETECTOR, "counted": False, "illinois": False, "precision": 0.0, "real_pairs": False,
                  "bridge": False, "angle_noise": False, "solve_crossing": False,
                  "relinearize": False, "position_noise": False, "angle_interpolation": False, "continued": False})]
    chosen = {**config, "detectors": [{TYPE_KEY: "coarseframe.run:Choice", "name": "fold",
                                       "params": {"missed_turns": True, "draws": 50}}]}
    assert record(chosen, 4)["detectors"][0]["params"] == {
        **FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False, "refine_by_points": False, "relinearize": False, "parity": False, "missed_turns": True, "draws": 50}
    assert record(config, FORMAT_VERSION) == config


def test_a_format_5_config_retries_along_the_secant_without_a_perturbation_cap() -> None:
    """Format 6 made the retries of a rejected step follow the last point's tangent, refused
    points that jumped to another branch and capped the stochastic perturbation: a format-5
    config gets the options that redo what it did,
    on the estimator it named or on the default one it ran; its own settings stay."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "reaction-network",
              "continuator": "newton", "continuator_params": {"step": 0.5}}
    read = record(config, 5)
    assert [(d["name"], d["params"]) for d in read["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False, "refine_by_points": False, "relinearize": False}), ("hopf", {**FORMAT_14_DETECTOR, "solve_crossing": False,
                  "relinearize": False, "position_noise": False, "angle_interpolation": False, "continued": False})]
    assert read["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "turn_noise_chord": False, "slow_tolerance": 0.0, "verify_points": False, "step": 0.5, "retry_along_tangent": False,
                                          "refuse_jumps": False, "detector_retries": False,
        "max_point_noise": 0.0, "reuse_point_linearizations": False,
                                          "slow_retry_chord": False, "krylov": 3, "refresh_diverged": True}
    assert (read["estimator"]["name"], read["estimator"]["params"]) == (
        "slow-subspace", {**FORMAT_13_ESTIMATOR, "expand": False, "max_step": 0.0})
    named = {**config, "estimator": {TYPE_KEY: "coarseframe.run:Choice",
                                     "name": "finite-difference",
                                     "params": {"max_step": 0.2}}}
    assert record(named, 5)["estimator"]["params"] == {**FORMAT_13_ESTIMATOR, "max_step": 0.2}
    other = {**config, "continuator": "my-plugin-continuator"}
    assert record(other, 5) == other


def test_a_format_6_config_linearizes_anew_and_refines_folds_by_tangents() -> None:
    """Format 7 kept a noisy point's own linearization once made, and fitted a noisy fold to
    the points around it where its refinement's tangents fail: a format-6 config of a
    shipped continuator gets the options that redo what it did; its own settings stay."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "no-oxidation-kmc",
              "continuator": "feedback", "continuator_params": {"step": 0.5}}
    read = record(config, 6)
    assert read["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "newton_fallback": False, "slow_first_step": False, "commensurate": False, "must_move_fallback": False, "turn_noise_chord": False, "slow_tolerance": 0.0, "stall_krylov": 0,
                                          "verify_points": False, "step": 0.5, "reuse_point_linearizations": False,
                                          "noisy_lqr": False, "slow_retry_chord": False,
                                          "slow_finish": False}
    assert [(d["name"], d["params"]) for d in read["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False, "refine_by_points": False}), ("hopf", {**FORMAT_14_DETECTOR, "solve_crossing": False,
                  "relinearize": False, "position_noise": False, "angle_interpolation": False, "continued": False})]
    assert record(config, FORMAT_VERSION) == config
    other = {**config, "continuator": "my-plugin-continuator"}
    assert record(other, 6) == other


def test_a_format_7_config_interpolates_exact_hopf_points() -> None:
    """Format 8 made the Hopf detector solve an exact model's located crossing
    (``solve_crossing``) and a noisy one's bracket relinearized and its errors include the
    points' position noise (``relinearize``, ``position_noise``, ``angle_interpolation``): a
    format-7 config's Hopf detector, chosen or the default, gets the options that redo what
    it did; its own setting stays."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "co-oxidation-ode",
              "continuator": "newton", "continuator_params": {"step": 0.5}}
    read = record(config, 7)
    assert [(d["name"], d["params"]) for d in read["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False}), ("hopf", {**FORMAT_14_DETECTOR, "solve_crossing": False,
                  "relinearize": False, "position_noise": False, "angle_interpolation": False, "continued": False})]
    assert read["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False,
                                          "jump_margin": 0.0, "stop_closed": False,
                                          **config["continuator_params"], "krylov": 3,
                                          "verify_points": False, "turn_noise_chord": False, "slow_tolerance": 0.0,
                                          "refresh_diverged": True, "slow_retry_chord": False}
    chosen = {**config, "detectors": [{TYPE_KEY: "coarseframe.run:Choice", "name": "hopf",
                                       "params": {"solve_crossing": True}}]}
    assert record(chosen, 7)["detectors"][0]["params"] == {
        **FORMAT_14_DETECTOR, "solve_crossing": True, "relinearize": False, "position_noise": False,
        "angle_interpolation": False, "continued": False}
    assert record(config, FORMAT_VERSION) == config


def test_a_format_6_feedback_config_places_poles_for_stochastic_models() -> None:
    """Format 7 made LQR the design of a stochastic model's loop where a ``feedback`` trace
    gives no designer and no poles (``noisy_lqr``): a format-6 feedback config gets the
    option that redoes its pole placement; its own settings, other continuators' configs and
    today's configs stay as they are."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "co-oxidation-kmc",
              "continuator": "feedback", "continuator_params": {"step": 0.5}}
    assert record(config, 6)["continuator_params"]["noisy_lqr"] is False
    chosen = {**config, "continuator_params": {"noisy_lqr": True}}
    assert record(chosen, 6)["continuator_params"]["noisy_lqr"] is True
    newton = {**config, "continuator": "newton"}
    assert "noisy_lqr" not in record(newton, 6)["continuator_params"]
    assert record(config, FORMAT_VERSION) == config
    assert "noisy_lqr" in record(config, 2)["continuator_params"]


def test_the_format_2_kmc_configuration_names_pole_placement(old_log: Path) -> None:
    """The format-2 KMC fixture is a default feedback trace of a stochastic model: read
    today, it runs pole placement (``noisy_lqr`` false), which its replay then redoes."""
    config = read_log(old_log).records("config")[0]
    assert config.continuator == "feedback"
    assert config.continuator_params["noisy_lqr"] is False


def test_a_format_8_config_takes_every_tangent_flip_for_a_fold() -> None:
    """Format 9 made a second flip of the tangents' dp/ds around one noisy fold noise
    (``one_per_crossing``), confirmed noisy points by a coarse step at them
    (``verify_points``): a format-8 config's fold detector, chosen or the default, and
    its continuator get the options that redo what it did; its own settings stay, today's
    config is unchanged."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "no-chain-ssa",
              "continuator": "feedback", "continuator_params": {"step": 0.5}}
    read = record(config, 8)
    assert [(d["name"], d["params"]) for d in read["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False}), ("hopf", {**FORMAT_14_DETECTOR, "continued": False})]
    assert read["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "newton_fallback": False, "slow_first_step": False, "commensurate": False, "must_move_fallback": False, "turn_noise_chord": False, "slow_tolerance": 0.0, "verify_points": False, "slow_retry_chord": False,
                                          "slow_finish": False, "stall_krylov": 0, "step": 0.5}
    chosen = {**config, "detectors": [{TYPE_KEY: "coarseframe.run:Choice", "name": "fold",
                                       "params": {"one_per_crossing": True}}]}
    assert record(chosen, 8)["detectors"][0]["params"] == {**FORMAT_13_FOLD,
                                                           "one_per_crossing": True,
                                                           "refute_unlocated": False,
                                                           "unrefined_reach": False,
                                                           "denoised_change": False, "precision": 0.0,
                                                           "tangent_retry": False}
    assert record(config, FORMAT_VERSION) == config


def test_a_format_8_config_runs_newton_picard_as_it_did() -> None:
    """Format 9 refined a slow-subspace Newton-Picard step by up to 6 products (``krylov``),
    shortened the step where a carried slow model diverged (``refresh_diverged``), kept the
    last point's slow model for a rejected step's retries (``slow_retry_chord``), took
    Newton-Picard steps in a ``feedback`` loop on the slow subspace (``slow_finish``) and
    followed a Hopf bracket's pair to its far end (``continued``): a
    format-8 config gets the values that redo what it ran (each continuator's own options
    only for it); its own settings stay, and today's configs are left alone."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "tubular-reactor",
              "continuator": "newton", "continuator_params": {"krylov": 4}}
    assert record(config, 8)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, 
        "krylov": 4, "refresh_diverged": True, "slow_retry_chord": False, "verify_points": False,
        "turn_noise_chord": False, "slow_tolerance": 0.0}
    assert [(d["name"], d["params"]) for d in record(config, 8)["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False}), ("hopf", {**FORMAT_14_DETECTOR, "continued": False})]
    feedback = {**config, "continuator": "feedback", "continuator_params": {}}
    assert record(feedback, 8)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "newton_fallback": False, "slow_first_step": False, "commensurate": False, "must_move_fallback": False, "slow_retry_chord": False,
                                                         "slow_finish": False,
                                                         "verify_points": False,
                                                         "turn_noise_chord": False, "slow_tolerance": 0.0,
                                                         "stall_krylov": 0}
    assert record(config, FORMAT_VERSION) == config
    other = {**config, "continuator": "my-plugin-continuator"}
    assert record(other, 8) == other


def test_a_format_9_config_settles_and_refines_to_the_tolerance() -> None:
    """Format 10 settled an exact trace's own slow-subspace points to ``slow_tolerance``,
    stopped an exact fold's refinement at the fold detector's ``precision`` and let a
    ``feedback`` loop whose carried slow model stalls go on by Krylov-refined steps
    (``stall_krylov``): a format-9 config gets the values that redo what it ran (``feedback``'s
    option only for it); its own settings stay, today's configs are left alone."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "tubular-reactor",
              "continuator": "newton", "continuator_params": {"slow_tolerance": 1e-6}}
    read = record(config, 9)
    assert read["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "turn_noise_chord": False, "slow_tolerance": 1e-6}
    assert [(d["name"], d["params"]) for d in read["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False}), ("hopf", {**FORMAT_14_DETECTOR, })]
    feedback = {**config, "continuator": "feedback", "continuator_params": {}}
    assert record(feedback, 9)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "newton_fallback": False, "slow_first_step": False, "commensurate": False, "must_move_fallback": False, "turn_noise_chord": False, "slow_tolerance": 0.0,
                                                         "stall_krylov": 0}
    assert record(config, FORMAT_VERSION) == config
    other = {**config, "continuator": "my-plugin-continuator"}
    assert record(other, 9) == other


def test_a_format_10_config_counts_a_noisy_folds_whole_change() -> None:
    """Format 11 adds to a noisy fold's error bar only the part of its refinement's last
    change that the change's noise does not explain (``denoised_change``), and takes a turn's
    noise over the chord (``turn_noise_chord``): a format-10 config gets the whole change and
    the step back, its own settings stay, today's configs are left alone."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "no-oxidation-kmc",
              "continuator": "feedback", "continuator_params": {}}
    assert [(d["name"], d["params"]) for d in record(config, 10)["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False}), ("hopf", {**FORMAT_14_DETECTOR, })]
    chosen = {**config, "detectors": [{TYPE_KEY: "coarseframe.run:Choice", "name": "fold",
                                       "params": {"denoised_change": True}}]}
    assert record(chosen, 10)["detectors"][0]["params"] == {**FORMAT_13_FOLD,
                                                             "refute_unlocated": False,
                                                             "unrefined_reach": False,
                                                             "denoised_change": True}
    assert record(config, 10)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "newton_fallback": False, "slow_first_step": False, "commensurate": False, "must_move_fallback": False, "turn_noise_chord": False}
    own = {**config, "continuator_params": {"turn_noise_chord": True}}
    assert record(own, 10)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "newton_fallback": False, "slow_first_step": False, "commensurate": False, "must_move_fallback": False, "turn_noise_chord": True}
    assert record(config, FORMAT_VERSION) == config


def test_a_format_11_feedback_config_designs_as_it_did() -> None:
    """Format 12 designs a slow model's loop in commensurate coordinates, redoes a failed
    design on fewer modes, has a slow loop's first Newton-Picard step, and grows a warm slow
    basis by residual directions: a format-11 ``feedback`` config gets all three loop options
    switched off and every format-11 config the slow-subspace estimator without ``expand``
    (named where it chose none); their own settings stay, today's configs are left alone."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "tubular-reactor",
              "continuator": "feedback", "continuator_params": {"commensurate": True}}
    assert record(config, 11)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "commensurate": True,
                                                        "newton_fallback": False,
                                                        "must_move_fallback": False,
                                                        "slow_first_step": False}
    blocks = {TYPE_KEY: "coarseframe.run:Choice", "name": "slow-subspace",
              "params": {**FORMAT_13_ESTIMATOR, "expand": False}}
    assert record(config, 11)["estimator"] == blocks
    newton = {**config, "continuator": "newton", "continuator_params": {}}
    assert record(newton, 11)["estimator"] == blocks
    assert record(newton, 11)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False,
                                                         "jump_margin": 0.0,
                                                         "stop_closed": False}
    chosen = {**newton, "estimator": {**blocks, "params": {"expand": True, "far_side": True}}}
    assert record(chosen, 11)["estimator"] == {
        **blocks, "params": {**FORMAT_15_ESTIMATOR, "expand": True, "far_side": True}}
    assert record(config, FORMAT_VERSION) == config


def test_a_format_12_config_reports_an_unreachable_fold_as_located() -> None:
    """Format 13 refutes the newest point of an exact trace where no extra point reaches its
    side of a fold (``refute_unlocated``), refuses a step over a pair of folds
    (``refuse_hairpins``), lets the jump test judge an exact point's side of 1 only clear
    of it (``jump_margin``), gives an unrefined fold its interpolation's reach as error
    (``unrefined_reach``) and stops once the branch closes (``stop_closed``): a format-12
    config's fold detector (named where it chose none) and continuator do none of these;
    their own settings stay, today's are left alone."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "no-chain-ode",
              "continuator": "newton", "continuator_params": {}}
    assert [(d["name"], d["params"]) for d in record(config, 12)["detectors"]] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False}), ("hopf", {**FORMAT_14_DETECTOR, })]
    assert record(config, 12)["continuator_params"] == {**FORMAT_13, "refuse_hairpins": False,
                                                         "jump_margin": 0.0,
                                                         "stop_closed": False}
    chosen = {**config, "continuator_params": {"refuse_hairpins": True, "jump_margin": 1e-6,
                                               "stop_closed": True},
              "detectors": [{TYPE_KEY: "coarseframe.run:Choice", "name": "fold",
                             "params": {"refute_unlocated": True,
                                        "unrefined_reach": True}}]}
    assert record(chosen, 12) == {**chosen, "continuator_params": {
        **FORMAT_13, **chosen["continuator_params"]}, "estimator": {
            TYPE_KEY: "coarseframe.run:Choice", "name": "slow-subspace",
            "params": FORMAT_13_ESTIMATOR}, "detectors": [{
                **chosen["detectors"][0], "params": {
                    **FORMAT_13_FOLD, **chosen["detectors"][0]["params"]}}]}
    assert record(config, FORMAT_VERSION) == config


def test_a_format_13_config_controlled_steps_by_one_tangent_and_let_them_shrink() -> None:
    """Format 14 controls an exact step by its two ends' tangents (``turn_between_tangents``),
    keeps a step's physical length when the scales shrink (``keep_step_length``), keeps a
    detector's extra points inside their bracket (``inner_points``), ends a trace whose
    noisy corrector runs past the parameter's bound there (``bounded_end``), settles an
    exact slow iteration inside the floor (``slow_points_on_floor``) and judges a
    one-side-grown central difference by its far side (``far_side``) and locates a noisy
    multiplier crossing across undecided points (``across_undecided``): a format-13 config of
    either continuator does none of these (one that chose no detectors ran fold, hopf and
    flip); its own settings stay, today's are left alone, and other records are untouched."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    for continuator in ("feedback", "newton"):
        config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "cubic",
                  "continuator": continuator, "continuator_params": {"max_turn": 20.0}}
        assert record(config, 13)["continuator_params"] == {
            "turn_between_tangents": False, "keep_step_length": False, "inner_points": False,
            "bounded_end": False, "slow_points_on_floor": False, **FORMAT_15, "max_turn": 20.0}
        assert record(config, 13)["estimator"]["params"] == FORMAT_13_ESTIMATOR
        assert [(d["name"], d["params"]) for d in record(config, 13)["detectors"]] == [
            ("fold", FORMAT_13_FOLD), ("hopf", FORMAT_14_DETECTOR), ("flip", FORMAT_14_DETECTOR)]
        chosen = {**config, "continuator_params": {"turn_between_tangents": True,
                                                   "keep_step_length": True,
                                                   "inner_points": True,
                                                   "bounded_end": True,
                                                   "slow_points_on_floor": True,
                                                   "project_bounds": True,
                                                   "floor_within_bounds": True,
                                                   "end_within_noise": True,
                                                   "edge_of_box": True,
                                                   "jump_counted": True},
                  "estimator": {TYPE_KEY: "coarseframe.run:Choice",
                                "name": "finite-difference",
                                "params": {"far_side": True, "at_bounds": True,
                                           "within_bounds": True}},
                  "detectors": [{TYPE_KEY: "coarseframe.run:Choice", "name": "fold",
                                 "params": {"across_undecided": True, "separate": True,
                                            "single_events": True}}]}
        assert record(chosen, 13) == chosen
        assert record(config, FORMAT_VERSION) == config
    assert record({"kind": "something else"}, 13) == {"kind": "something else"}


def test_a_format_14_config_judged_a_step_over_several_crossings_as_one() -> None:
    """Format 15 separates an exact step over several crossings of one kind into pieces
    (the fold, Hopf and flip detectors' ``separate``): a format-14 config's detectors, named
    or not (then fold, hopf and flip), do not; its own settings stay, today's are left
    alone, and other records are untouched."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "cubic",
              "continuator": "newton"}
    assert [(d["name"], d["params"]) for d in record(config, 14)["detectors"]] == [
        (name, FORMAT_14_DETECTOR) for name in ("fold", "hopf", "flip")]
    chosen = {**config, "detectors": [
        {TYPE_KEY: "coarseframe.run:Choice", "name": "hopf", "params": {"separate": True}},
        {TYPE_KEY: "coarseframe.run:Choice", "name": "fold", "params": {"refinements": 2}}]}
    assert [d["params"] for d in record(chosen, 14)["detectors"]] == [
        {"separate": True, **FORMAT_15_DETECTOR}, {**FORMAT_14_DETECTOR, "refinements": 2}]
    assert record(config, FORMAT_VERSION) == config
    assert record({"kind": "something else"}, 14) == {"kind": "something else"}


def test_a_format_15_config_clipped_iterates_and_separated_steps_by_its_own_count() -> None:
    """A trace config of format 15 or older evaluated an exact iterate outside the bounds
    clipped, ended a noisy trace at p_range's end by a step however short, moved a
    deterministic stencil inward at a bound, perturbed a coordinate relative to max(1, |x|)
    however narrow its box, and separated a step by each detector's own count; its own
    settings stay, and today's configs read back as they are."""
    from coarseframe.log.upgrade import record
    from coarseframe.serialize import TYPE_KEY

    config = {TYPE_KEY: "coarseframe.run:TraceConfig", "model": "cubic",
              "continuator": "feedback", "continuator_params": {"end_within_noise": True}}
    upgraded = record(config, 15)
    assert upgraded["continuator_params"] == {**FORMAT_15, "end_within_noise": True}
    assert upgraded["estimator"]["name"] == "slow-subspace"
    assert upgraded["estimator"]["params"] == FORMAT_15_ESTIMATOR
    assert [(d["name"], d["params"]) for d in upgraded["detectors"]] == [
        (name, FORMAT_15_DETECTOR) for name in ("fold", "hopf", "flip")]
    for name in ("regression", "stability"):
        chosen = {**config, "estimator": {TYPE_KEY: "coarseframe.run:Choice", "name": name,
                                          "params": {"points": 2}}}
        assert record(chosen, 15)["estimator"]["params"] == {"within_bounds": False,
                                                             "points": 2}
    assert record(config, FORMAT_VERSION) == config
