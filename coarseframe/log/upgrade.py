"""Logs of older format versions, read in today's record vocabulary.

Format 16 (:func:`_format_15`): an exact corrector's iterate outside the coarse bounds is
moved onto them before it is evaluated, and a point settled outside them by no more than its
last correction lies on them (``project_bounds``); a deterministic central difference that
does not fit inside the bounds is one-sided at the point, to second order (``at_bounds``);
a state coordinate's perturbation, and an exact iterate's floor, is relative to no more than
the width of its bounds (``within_bounds``, ``floor_within_bounds``); a noisy trace within 4
standard errors of p of p_range's end has reached it (``end_within_noise``); a trace whose
first step from its last point left the coarse bounds and whose shorter ones all failed
stops with ``left_bounds`` (``edge_of_box``); a turn of p across which the number of real
multipliers above 1 changed is no jump to another branch (``jump_counted``); and a separated
step is halved until each piece holds one event of any kind, a Hopf point hidden between two
nodes and a branch point beside a fold included (``single_events``).
Before: a branch lying on a bound was refused past a transcritical point; a variable near
1e-3 in a narrow box was perturbed outside it; a Schlögl trace turned back at the end of
its range; and a Hopf point taken in one step between two nodes was reported as a
multiplier crossing.

Format 15 (:func:`_format_14`): an exact step across which more than one multiplier (or
complex pair) crossed the circle the same way, as the counts at its two ends show beyond
what collisions off the circle explain, is halved by the fold, Hopf or flip detector's
extra points until each piece holds one crossing, and each is located (``separate``);
before, a test of sign saw one crossing, or none where two cancelled, and the Hopf
detector located the leading pair's: two branch points of a Chafee-Infante PDE and the
second Hopf point of a Brusselator chain, each crossed in one step with another, went
unreported.

Format 14 (:func:`_format_13`): an exact trace's step control aims at a third of
``max_turn`` for the angle between the branch tangents at a step's two ends
(``turn_between_tangents``); before, for the smaller of its turns from the secant and from
the last point's tangent to the chord, half the branch's turn on a circle and blind to where
the branch bends after the chord. After a point the step grows by as much as the
new scales measure the last chord longer than the old ones did (``keep_step_length``), so
that its physical length shrinks only when step control shrinks it; before, after short
steps at a fold the scales (recent spacings) shrank with them and the steps shrank
physically for a dozen points more. A detector's extra point solved along a bracket end's
tangent that lands outside the bracket is solved again on the chord's hyperplane
(``inner_points``); before, it was taken, and a Hopf point's regula falsi could close in on
a place outside the crossing. A trace whose noisy corrector runs past the parameter's
bound, where p_range ends there too, from a point within 4 standard errors of p of it ends
there (``bounded_end``); before, its steps shrank to step_underflow. An exact iteration on
a slow-subspace model settles only once its residuals are inside the floor
(``slow_points_on_floor``); before, where its rate promised the floor at the next iterate,
at a one-step estimate by the slow model alone, which left the tubular reactor's points up
to 2.7e-5 off with slow_tolerance 1e-8. A ``failed_step`` record says whether the
simulator returned a state beyond the model's coarse_bounds (``left_bounds``; older records
read back false), and a trace that stops on such failures has the stop reason
``left_bounds``. A stochastic central difference grown by one side is
judged by its side farther from the base run, for the share of the stencil it covers
(``far_side``); before, by its lower side as half the stencil, which at a lower bound is the
base run itself: no realization responded and the step grew to its cap. The fold detector
locates a noisy real multiplier's crossing of 1 between the last two points whose sides the
noise decides, with undecided ones between (``across_undecided``); before, between
neighbours only, and a crossing whose neighbours straddled 1 went unreported.

Format 13 (:func:`_format_12`): where an exact model's fold (or multiplier crossing)
between the last two points cannot be located because no extra point reaches the newest
point's side, that point is refuted and the step retried shorter (the fold detector's
``refute_unlocated``): the step had jumped to another branch; before, the fold was reported
with an error bar where the jump left it. An exact trace's step whose cubic Hermite curve
turns twice in p is refused and retried shorter (``refuse_hairpins``): it passed over a pair
of folds, which went unreported. The jump test counts an exact point's side of 1 only where
its real multipliers lie farther than ``jump_margin`` (1e-5) from 1; before, every side
counted, and along a flat fold the points' own errors read as jumps. A ``feedback`` arc of
an exact model whose design fails because the parameter has no authority over a mode that
must move is corrected by Newton steps on the same model (``newton_fallback``); before, the
step was rejected. A fold no extra point refined has its interpolation's reach beyond its
bracket in its error bar (``unrefined_reach``; before, an exact one had none). A trace
whose step passes back over its first point stops, reason ``closed`` (``stop_closed``:
the branch is an isola; before, it went round again). The detectors now run before a point is accepted,
so a log holds a point's record after its detectors' coarse steps (no translation: records
are read by topic, and a replay recomputes the order).

Format 12 (:func:`_format_11`): a ``feedback`` loop on the slow subspace is designed on slow
coordinates measured in the arc's scaled units (``commensurate``; before, V^T dx in physical
units, so that a variable with a small scale made the PBH test find every mode
uncontrollable), and a failed design of the modes with |mu| >= ``fast`` is redone on fewer
of them, down to those that must move (``must_move_fallback``; before, the step was
rejected); the loop's first iterate on an exact slow model has the carried model's
Newton-Picard step for a closed-loop move that would run away (``slow_first_step``; before,
the move was taken and the step rejected). A warm slow basis whose Ritz pairs miss their
tolerance grows by their residual directions, a product each (the ``slow-subspace``
estimator's ``expand``; before, a whole new block of subspace iteration).

Format 11 (:func:`_format_10`): the interpolation error that a noisy fold's error bar adds
to its noise is the part of the refinement's last change that the change's own noise does
not explain (the fold detector's ``denoised_change``); before, the whole change, so that
the noise counted twice and the fold intervals came out about twice too wide. The turn that
a step's noise explains is that noise over the chord's length, not the step's
(``turn_noise_chord``): a loop that settled far along its hyperplane had been let through.
A point that settles beyond the end of ``p_range`` ends the trace, and the default start's
second point and a finite-difference estimate's parameter step are fractions of the
parameter's window where that is narrower than max(1, |p|) (neither redone for older logs:
there the next arc was taken from beyond the window, and where its noisy secant pointed back
into it the trace went back along the branch it came by; a window narrower than the steps
was stepped out of, and the trace failed at its start).

Format 10 (:func:`_format_9`): an exact trace's own points on the slow subspace, and the
Hopf detector's extra points there, settle to ``slow_tolerance`` (1e-8), not to the
continuation's ``tolerance``; the fold detector stops refining an exact fold once its
location moves by less than ``precision`` (1e-10), and solves an extra point that the
hyperplane across the bracket's chord misses along the left end's tangent
(``tangent_retry``); and where a ``feedback`` loop's carried slow model stalls, the loop goes
on by Krylov-refined Newton-Picard steps (``stall_krylov``) instead of starting again from a
fresh estimate. A loop that settles with the parameter outside its bounds finds no point
for a detector either, as for the trace's own arcs (not redone for older logs: a detector
that took such a point ended its trace with the parameter's range error).

Format 9 (:func:`_format_8`): a ``newton`` trace on the slow subspace refines each
Newton-Picard step by up to 6 Jacobian-vector products (``krylov``, 3 before) and, where the
carried slow model's iteration diverges, shortens the step without a fresh model's try
(``refresh_diverged``); the retries of a rejected step start from the last point's slow model
(``slow_retry_chord``); with ``finish``, a ``feedback`` loop on the slow subspace takes
Newton-Picard steps on its Broyden-updated reduced operator (``slow_finish``); the Hopf
detector judges a bracket's far end by the pair that
continues the near end's leading one (``continued``). Near a noisy fold, a
second change of sign of the tangents' dp/ds since the last point whose side of a multiplier
at 1 the noise decides is taken for noise, not another fold (the fold detector's
``one_per_crossing``); a noisy loop's settled point is confirmed by a coarse step at it
(``verify_points``).

Format 8 (:func:`_format_7`): the Hopf detector solves one more point at an exact model's
located crossing, whose pair gives the frequency and, where it is real, shows the crossing
a neutral saddle (``solve_crossing``).

In the same format (neither had been released), a start of known points may first solve
them by coarse Newton on the run's timestepper (``Start.polish``: a fold sweep's local
traces start so), and ``fold-curve --sweep`` logs its branch and each local trace as runs,
its own records on topic ``sweep`` (:mod:`coarseframe.log.sweep`). For these, older logs
need no translation: a start they recorded has no ``polish``, and its default, 0, takes the
points as given, as they ran; none holds a sweep. A format-7 reader refuses such logs
("upgrade coarseframe") rather than calling a config whose start has a ``polish`` a damaged
record.

Format 7 (:func:`_format_6`): a stochastic model's point, once linearized at itself (by the
fold detector or for a retry's tangent), keeps that linearization
(``reuse_point_linearizations``), and a noisy fold that a point around it overtakes in p
is fitted to all those points (``refine_by_points``); the ``feedback`` continuator designs a
stochastic model's loop by LQR with default weights where no designer and no poles were
given (``noisy_lqr``; before, by pole placement at the default poles). A log may hold
several runs, each from its ``config`` record to the next (the one-parameter trace
and the curves of ``fold-curve`` and ``hopf-curve``, after a ``Command`` record naming the
command), and a run's config describe a two-parameter curve's map (``TraceConfig.curve``);
older logs need no translation for that: they hold one run, and a config without ``curve``
is a one-parameter trace's (its default, None).

Format 6 (:func:`_format_5` gives older configs the options that redo what they did): the
retries of a rejected step leave the last point along its branch tangent
(``retry_along_tangent``; a stochastic model's from a linearization at the point), a point
beyond a turn of p with no multiplier crossing 1 is refused as a jump to another branch
(``refuse_jumps``), a simulator failure in a detector's solve is one of the
``failure_retries`` (``detector_retries``), a point whose noise exceeds a quarter of the
scales is refused (``max_point_noise``), the fold detector linearizes a noisy fold's bracket
at its points (``relinearize``), and the
perturbation of the stochastic finite differences is at most ``max_step`` (0.1) of
max(1, |value|).

Format 5 (:func:`_format_4` gives older configs the options that redo what they did):
the fold detector reports a turn of p that neither the tangents nor a multiplier crossing
showed, beyond the noise of three points (``missed_turns``); slow-subspace traces changed:
warm starts trimmed to the previous basis's leading directions, the last point's slow model
carried to the next predictor (``slow_chord``), the fold detector's multiplier-crossing test
by the parity of the real multipliers above 1, Newton-Picard steps refined by
Jacobian-vector products (``newton``'s ``krylov``); and the Hopf detector asks that the
number of multipliers outside the circle change (``counted``), its regula falsi became the
Illinois rule, refined to ``precision``;
and it gave the ``feedback`` continuator options for exact models (``finish``: Newton steps
once the loop's model is verified; ``secant_memory``: the carried model fitted to several of
the loop's moves) and pole placement a fallback onto the slow modes where the whole-spectrum
placement misses (``slow_fallback``, of the ``pole-placement`` designer and of the
continuator's default one).
Also in format 5, the Hopf detector continues a complex pair at one end of a bracket by the
real pair it collided into at the other (``real_pairs``), bridges a point within the noise of
|mu| = 1 (``bridge``), and includes the noise of the bracket's angles in a frequency's
standard error (``angle_noise``); format-4 configs run it with these off too.

Format 4 changed the default of the ``finite-difference`` estimator, which both built-in
continuators linearize with, from forward differences for stochastic models to central ones
(the forward ones were biased by several standard errors where Phi_T is curved), grown on one
side when too small to respond to; an older config names the estimator with its old options.
The same version made the matrix-free slow subspace (``slow-subspace``, dense finite
differences up to m = 16) the continuators' default estimator: an older config that chose no
estimator names ``finite-difference``, the dense path it ran (:func:`_format_3`).

Format 3 recorded failed coarse steps (topic ``failed_step``) and options that change what a
trace does (``failure_retries``, ``runaway``, ``bounds_floor``, ``chord``, ``settle_once``,
``forward_points``, ``rms_distance``, the fold detector's ``two_sided``, the ``hopf`` detector
among the defaults); a format-2 config gets their format-2 values.

Format 2 (coarseframe 0.2) moved every record class into :mod:`coarseframe.results`, renamed
fields to one vocabulary (``x_stderr``, ``covariance``, ``coarse_steps``, B of shape (m,)) and
replaced folds by special points (topic ``fold`` became ``special_point``). A format-1 message
is translated at the JSON level, before decoding, so the records of an old log equal those a
run of today's code announces: replay and resume of old logs go on working. Nothing that a
format-1 log did not record is invented: a fold's ``x_stderr`` (not recorded then) reads back
as NaN.
"""

from __future__ import annotations

from typing import Any

from coarseframe.serialize import TYPE_KEY

_RESULTS = "coarseframe.results"

_FORMAT_1_CLASSES: dict[str, tuple[str, dict[str, str]]] = {
    "coarseframe.estimate:SteadyState": (
        f"{_RESULTS}:SteadyState",
        {"stderr": "x_stderr", "cov": "covariance", "steps": "coarse_steps"}),
    "coarseframe.estimate:Linearization": (
        f"{_RESULTS}:Linearization",
        {"phi": "base_mean", "phi_stderr": "base_stderr", "cov": "covariance",
         "steps": "coarse_steps"}),
    "coarseframe.estimate:Spectrum": (f"{_RESULTS}:Spectrum", {}),
    "coarseframe.design:Design": (f"{_RESULTS}:Design", {}),
    "coarseframe.design:Controllability": (f"{_RESULTS}:Controllability", {}),
    "coarseframe.design:UncontrollableMode": (f"{_RESULTS}:UncontrollableMode", {}),
    "coarseframe.correct:LoopIteration": (f"{_RESULTS}:LoopIteration", {}),
    "coarseframe.continuation:StepDecision": (f"{_RESULTS}:StepDecision", {}),
    "coarseframe.continuation:Stop": (f"{_RESULTS}:Stop", {}),
    "coarseframe.results:Fold": (f"{_RESULTS}:SpecialPoint", {}),
    "coarseframe.results:Branch": (f"{_RESULTS}:Branch", {"folds": "special_points"}),
}
"""Format-1 class tag -> (today's tag, {old field: new field})."""

_FORMAT_1_TOPICS = {"fold": "special_point"}

_ARCLENGTH = ("feedback", "newton")
"""The shipped continuators whose options (:class:`~coarseframe.continuation.ContinuationConfig`)
a translated config may set."""


def _arclength_config(data: Any) -> bool:
    """Whether ``data`` is the encoded config of a trace by a shipped continuator."""
    return (isinstance(data, dict) and data.get(TYPE_KEY) == "coarseframe.run:TraceConfig"
            and data.get("continuator") in _ARCLENGTH)


def topic(name: str, version: int) -> str:
    """Today's name of a topic written by format ``version``."""
    return _FORMAT_1_TOPICS.get(name, name) if version < 2 else name


_FORMAT_7_HOPF = {"solve_crossing": False, "relinearize": False, "position_noise": False,
                  "angle_interpolation": False}
"""Hopf detector options added with format 8, at the values that redo what format 7 did: an
exact model's frequency interpolated across the refined bracket, and a crossing reported
wherever a pair at one end of it was complex; a noisy model's bracket located with the
linearizations its points carry (made at their predictors), and its standard errors from the
pairs' own noise alone."""


def _format_7(data: Any) -> Any:
    """A config of format 7 or older interpolated an exact model's Hopf point between its
    bracket's ends, and took a noisy one's errors from its pairs' own noise: its Hopf
    detector says so explicitly."""
    if not _arclength_config(data):
        return data
    return {**data, "detectors": _detectors_with(data, {"hopf": _FORMAT_7_HOPF})}


_FORMAT_8_CONTINUATION = {"slow_retry_chord": False, "verify_points": False}
"""Continuation options added with format 9, at the values that redo what format 8 did: a
rejected step's retries with fresh slow models, a noisy loop's settled estimate taken without
a coarse step at it."""

_FORMAT_8_NEWTON = {"krylov": 3, "refresh_diverged": True}
"""``newton`` options added or changed with format 9, at the values format 8 ran."""

_FORMAT_8_FEEDBACK = {"slow_finish": False}
"""``feedback`` option added with format 9, likewise."""

_FORMAT_8_HOPF = {"continued": False}
"""Hopf detector option added with format 9, likewise."""

_FORMAT_8_FOLD = {"one_per_crossing": False}
"""Fold detector option added with format 9, likewise: every change of sign of the tangents'
dp/ds a fold."""


def _format_8(data: Any) -> Any:
    """A config of format 8 or older refined a slow-subspace Newton-Picard step by at most 3
    products, tried a fresh slow model wherever the carried one failed, made fresh ones for
    a rejected step's retries, ran a ``feedback`` loop on the slow subspace without Newton
    steps, compared a Hopf bracket's leading pairs, took every change of sign of a noisy
    branch's tangents for a fold and a noisy loop's settled estimate as the point: its
    continuator and its detectors say so explicitly (its own settings stay)."""
    if not _arclength_config(data):
        return data
    options = {**_FORMAT_8_CONTINUATION,
               **{"newton": _FORMAT_8_NEWTON,
                  "feedback": _FORMAT_8_FEEDBACK}.get(data.get("continuator"), {})}
    return {**data, "continuator_params": {**options,
                                           **(data.get("continuator_params") or {})},
            "detectors": _detectors_with(data, {"fold": _FORMAT_8_FOLD,
                                                "hopf": _FORMAT_8_HOPF})}


_FORMAT_9_CONTINUATION = {"slow_tolerance": 0.0}
"""Continuation option added with format 10, at the value that redoes what format 9 did:
every point settled to ``tolerance``."""

_FORMAT_9_FEEDBACK = {"stall_krylov": 0}
"""``feedback`` option added with format 10, likewise: a stalled carried slow model gave up
for a fresh estimate."""

_FORMAT_9_FOLD = {"precision": 0.0, "tangent_retry": False}
"""Fold detector options added with format 10, likewise: exact folds refined until the
location moved by less than the continuation's tolerance, and left as located where an
extra point's solve failed."""


def _format_9(data: Any) -> Any:
    """A config of format 9 or older settled every exact point to the continuation's
    tolerance, refined exact folds to it (giving up at a failed solve), and (``feedback``)
    gave up a stalled carried slow model for a fresh estimate: its continuator and its fold
    detector say so explicitly (its own settings stay)."""
    if not _arclength_config(data):
        return data
    options = {**_FORMAT_9_CONTINUATION,
               **(_FORMAT_9_FEEDBACK if data.get("continuator") == "feedback" else {})}
    return {**data, "continuator_params": {**options,
                                           **(data.get("continuator_params") or {})},
            "detectors": _detectors_with(data, {"fold": _FORMAT_9_FOLD})}


_FORMAT_10_FOLD = {"denoised_change": False}
"""Fold detector options added with format 11, at the values that redo what format 10 did."""

_FORMAT_10_CONTINUATION = {"turn_noise_chord": False}
"""Continuation options added with format 11, at the values that redo what format 10 did."""


def _format_10(data: Any) -> Any:
    """A config of format 10 or older added a noisy fold's whole last change to its error
    bar and took a turn's noise over the step: its continuator and its fold detector say so
    explicitly (their own settings stay)."""
    if not _arclength_config(data):
        return data
    return {**data, "continuator_params": {**_FORMAT_10_CONTINUATION,
                                           **(data.get("continuator_params") or {})},
            "detectors": _detectors_with(data, {"fold": _FORMAT_10_FOLD})}


_FORMAT_11_FEEDBACK = {"slow_first_step": False, "commensurate": False,
                       "must_move_fallback": False}
"""``feedback`` options added with format 12, at the values that redo what format 11 did."""


_FORMAT_11_SLOW_SUBSPACE = {"expand": False}
"""``slow-subspace`` option added with format 12, likewise: a new block at every iteration."""


def _format_11(data: Any) -> Any:
    """A config of format 11 or older replaced a slow basis that missed its tolerance by a
    new block of subspace iteration, and (``feedback``) designed a slow model's loop in
    physical slow coordinates, rejected a step whose design failed and took a slow loop's
    first move whatever it was: it says so explicitly (its own settings stay)."""
    if not _arclength_config(data):
        return data
    data = {**data, "estimator": _estimator_with(data, ("slow-subspace",),
                                                 _FORMAT_11_SLOW_SUBSPACE)}
    if data.get("continuator") != "feedback":
        return data
    return {**data, "continuator_params": {**_FORMAT_11_FEEDBACK,
                                           **(data.get("continuator_params") or {})}}


_FORMAT_12_FOLD = {"refute_unlocated": False, "unrefined_reach": False}
"""Fold detector options added with format 13, at the values that redo what format 12 did."""

_FORMAT_12_CONTINUATION = {"refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False}
"""Continuation options added with format 13, likewise."""

_FORMAT_12_FEEDBACK = {"newton_fallback": False}
"""``feedback`` option added with format 13, likewise."""


def _format_12(data: Any) -> Any:
    """A config of format 12 or older reported an exact fold its extra points could not
    reach as located, with an error bar, accepted a step over a pair of folds, judged
    every exact point's side of 1 in the jump test and (``feedback``) rejected a step whose
    design failed for want of authority: its continuator and its fold detector say so
    (their own settings stay)."""
    if not _arclength_config(data):
        return data
    options = {**_FORMAT_12_CONTINUATION,
               **(_FORMAT_12_FEEDBACK if data.get("continuator") == "feedback" else {})}
    return {**data, "continuator_params": {**options,
                                           **(data.get("continuator_params") or {})},
            "detectors": _detectors_with(data, {"fold": _FORMAT_12_FOLD})}


_FORMAT_13_CONTINUATION = {"turn_between_tangents": False, "keep_step_length": False,
                           "inner_points": False, "bounded_end": False,
                           "slow_points_on_floor": False}
"""Continuation options added with format 14, at the values that redo what format 13 did."""

_FORMAT_13_FOLD = {"across_undecided": False}
"""The fold detector's option added with format 14, likewise: a noisy multiplier crossing
was looked for between neighbours only. (A format-13 config that chose no detectors ran
fold, hopf and flip, the defaults since the flip detector came within format 13; older
formats' configs name theirs by now.)"""

_FORMAT_13_ESTIMATOR = {"far_side": False}
"""The estimators' option added with format 14, likewise: a stochastic central difference
grown by one side was judged by its lower side, counted as half the stencil."""


def _format_13(data: Any) -> Any:
    """A config of format 13 or older controlled an exact step by its turn from one end's
    tangent to the chord only, let a step's physical length shrink with the scales, took
    a detector's extra point wherever it landed, shrank steps at a bounded range's end,
    settled an exact slow-subspace iteration short of the floor, judged a stochastic
    central difference grown by one side by its lower side, and looked for a noisy
    multiplier crossing between neighbours only: its continuator, estimator and fold
    detector say so (their own settings stay)."""
    if not _arclength_config(data):
        return data
    return {**data, "estimator": _estimator_with(data, ("finite-difference", "slow-subspace"),
                                                 _FORMAT_13_ESTIMATOR),
            "detectors": _detectors_with(data, {"fold": _FORMAT_13_FOLD},
                                         ("fold", "hopf", "flip")),
            "continuator_params": {**_FORMAT_13_CONTINUATION,
                                   **(data.get("continuator_params") or {})}}


_FORMAT_14_DETECTOR = {"separate": False}
"""The fold, Hopf and flip detectors' option added with format 15, at the value that redoes
what format 14 did: a step over several crossings of one kind was judged by a test of sign
(or the leading pair), as one crossing or none."""


def _format_14(data: Any) -> Any:
    """A config of format 14 or older judged a step over several crossings of one kind as
    one crossing (or none): its fold, Hopf and flip detectors say so (their own settings
    stay; a config that chose no detectors ran those three)."""
    if not _arclength_config(data):
        return data
    return {**data, "detectors": _detectors_with(
        data, dict.fromkeys(("fold", "hopf", "flip"), _FORMAT_14_DETECTOR),
        ("fold", "hopf", "flip"))}


_FORMAT_15_CONTINUATION = {"project_bounds": False, "floor_within_bounds": False,
                           "end_within_noise": False, "edge_of_box": False,
                           "jump_counted": False}
"""Continuation options added with format 16, at the values that redo what format 15 did: an
exact iterate outside the coarse bounds was evaluated clipped while the corrector went on
from outside, its floor was relative to 1 + |x_j| however narrow the bounds, a noisy trace
next to p_range's end took a step shortened to end there, a branch heading out of the box
stopped with step_underflow, and a turn of p was judged a jump by the sign of prod(1 - mu)
alone."""

_FORMAT_15_ESTIMATOR = {"at_bounds": False, "within_bounds": False}
"""The finite-difference and slow-subspace estimators' options added with format 16,
likewise: a deterministic stencil that did not fit inside the bounds was moved inward, and a
state coordinate's step was relative to max(1, |x_j|) however narrow its bounds."""

_FORMAT_15_PERTURBATIONS = {"within_bounds": False}
"""The regression and stability estimators' option added with format 16, likewise."""

_FORMAT_15_DETECTOR = {"single_events": False}
"""The fold, Hopf and flip detectors' option added with format 16, likewise: a separated
step was halved by the detector's own count alone."""


def _format_15(data: Any) -> Any:
    """A config of format 15 or older evaluated an exact iterate outside the bounds clipped,
    ended a noisy trace at p_range's end by a step however short, moved a deterministic
    stencil inward at a bound, perturbed a coordinate relative to max(1, |x_j|) however
    narrow its box, and separated a step by each detector's own count: its continuator,
    estimator and fold, Hopf and flip detectors say so (their own settings stay)."""
    if not _arclength_config(data):
        return data
    estimator = _estimator_with(data, ("finite-difference", "slow-subspace"),
                                _FORMAT_15_ESTIMATOR)
    estimator = _estimator_with({"estimator": estimator}, ("regression", "stability"),
                                _FORMAT_15_PERTURBATIONS)
    return {**data, "estimator": estimator,
            "detectors": _detectors_with(
                data, dict.fromkeys(("fold", "hopf", "flip"), _FORMAT_15_DETECTOR),
                ("fold", "hopf", "flip")),
            "continuator_params": {**_FORMAT_15_CONTINUATION,
                                   **(data.get("continuator_params") or {})}}


def record(data: Any, version: int) -> Any:
    """The encoded record ``data`` (parsed JSON) of format ``version``, in today's terms."""
    if version < 2:
        data = _format_1(data)
    if version < 3:
        data = _format_2(data)
    if version < 4:
        data = _format_3(data)
    if version < 5:
        data = _format_4(data)
    if version < 6:
        data = _format_5(data)
    if version < 7:
        data = _format_6(data)
    if version < 8:
        data = _format_7(data)
    if version < 9:
        data = _format_8(data)
    if version < 10:
        data = _format_9(data)
    if version < 11:
        data = _format_10(data)
    if version < 12:
        data = _format_11(data)
    if version < 13:
        data = _format_12(data)
    if version < 14:
        data = _format_13(data)
    if version < 15:
        data = _format_14(data)
    return _format_15(data) if version < 16 else data


_DEFAULT_DETECTORS = ("fold", "hopf")
"""The shipped continuators' default detectors (a config that chose none ran these)."""


def _choice(name: str) -> dict[str, Any]:
    return {TYPE_KEY: "coarseframe.run:Choice", "name": name, "params": {}}


def _estimator_with(data: dict[str, Any], names: tuple[str, ...],
                    options: dict[str, Any]) -> dict[str, Any]:
    """The config's estimator choice (the default ``slow-subspace`` for one that chose none,
    format 4 on), given ``options`` unless it set them, where its name is one of ``names``."""
    estimator = data.get("estimator") or _choice("slow-subspace")
    if estimator.get("name") not in names:
        return estimator
    return {**estimator, "params": {**options, **(estimator.get("params") or {})}}


def _detectors_with(data: dict[str, Any], added: dict[str, dict[str, Any]],
                    defaults: tuple[str, ...] = _DEFAULT_DETECTORS) -> list[Any]:
    """The config's detector choices (``defaults`` for one that chose none), each one named
    in ``added`` given those options unless it set them."""
    detectors = data.get("detectors")
    if detectors is None:
        detectors = [_choice(name) for name in defaults]
    return [{**d, "params": {**added[d["name"]], **(d.get("params") or {})}}
            if isinstance(d, dict) and d.get("name") in added else d for d in detectors]


_FORMAT_2_CONTINUATION = {"failure_retries": 0, "runaway": 0.0, "bounds_floor": 0.0,
                          "chord": False, "settle_once": False, "forward_points": False,
                          "rms_distance": False}
"""Continuation options added with format 3, at the values that redo what format 2 did."""

_FORMAT_2_FOLD = {"two_sided": False}
"""Fold detector options added with format 3, likewise."""


def _format_2(data: Any) -> Any:
    """Format 2 ended a trace at its first simulator failure, let a corrector's iterates go
    anywhere within the parameter's bounds, scaled coordinates without regard to their
    bounds, detected folds only (refined from one side), and took exact points as format 1
    did (a fresh estimate at every predictor and point, settling over a window, Euclidean
    arclength): its configs say so explicitly."""
    if not _arclength_config(data):
        return data
    params = dict(data.get("continuator_params") or {})
    return {**data, "continuator_params": {**_FORMAT_2_CONTINUATION, **params},
            "detectors": _detectors_with(data, {"fold": _FORMAT_2_FOLD}, ("fold",))}


def _format_1(data: Any) -> Any:
    if isinstance(data, list):
        return [_format_1(item) for item in data]
    if not isinstance(data, dict):
        return data
    data = {key: _format_1(value) for key, value in data.items()}
    tag = data.get(TYPE_KEY)
    if tag == "coarseframe.continuators:Start":
        return {**data, "transient": 0.0}  # format 1 started by plain simulation
    if tag not in _FORMAT_1_CLASSES:
        return _config(data) if tag == "coarseframe.run:TraceConfig" else data
    new_tag, renamed = _FORMAT_1_CLASSES[tag]
    data = {renamed.get(key, key): value for key, value in data.items()}
    data[TYPE_KEY] = new_tag
    if tag == "coarseframe.results:Fold":
        shape = data["x"].get("shape", [0]) if isinstance(data.get("x"), dict) else [0]
        data.update(kind="fold", detector="fold",
                    x_stderr={"__ndarray__": "float64", "shape": shape,
                              "data": ["NaN"] * int(shape[0])})
    return data


def _config(data: dict[str, Any]) -> dict[str, Any]:
    """Format 1 set the fold refinements as a continuator option (today the fold detector has
    them, with more for exact models, closing the bracket from both sides), judged steps by
    their turn from the secant alone, estimated a fresh linear model by the estimator at every
    predictor and point, settled exact iterations over settle_window iterates, measured
    arclength in the Euclidean norm, and its default start simulated without a transient
    phase: its configs say so explicitly, so replay and resume redo what the run did."""
    if data.get("start") is None:
        data = {**data, "start": {TYPE_KEY: "coarseframe.continuators:Start", "transient": 0.0}}
    if data.get("continuator") not in _ARCLENGTH:
        return data
    params = dict(data.get("continuator_params") or {})
    refinements = params.pop("fold_refinements", 3)
    params.update(turn_from_tangent=False, chord=False, settle_once=False,
                  forward_points=False, rms_distance=False)
    fold = {TYPE_KEY: "coarseframe.run:Choice", "name": "fold",
            "params": {"refinements": refinements, "exact_refinements": refinements,
                       "two_sided": False}}
    return {**data, "continuator_params": params, "detectors": [fold]}


_FORMAT_3_ESTIMATOR = {"one_sided": "auto", "grow_one_side": False}
"""The ``finite-difference`` options that redo what formats 1 to 3 did by default: forward
differences for stochastic models, central ones for deterministic models, and a stochastic
central difference grown on both sides every round."""


def _format_3(data: Any) -> Any:
    """A config of format 3 or older names its built-in continuator's estimator with the old
    options (a chosen ``finite-difference`` estimator gets them too, unless it set them): one
    that chose none ran dense finite differences, not today's default ``slow-subspace``."""
    if not _arclength_config(data):
        return data
    estimator = data.get("estimator")
    if estimator is None:
        estimator = {TYPE_KEY: "coarseframe.run:Choice", "name": "finite-difference",
                     "params": {}}
    if estimator.get("name") != "finite-difference":
        return data
    params = {**_FORMAT_3_ESTIMATOR, **(estimator.get("params") or {})}
    return {**data, "estimator": {**estimator, "params": params}}


_FORMAT_4_SLOW_SUBSPACE = {"trim": False}
"""The ``slow-subspace`` options that redo what format 4 did: a warm start kept the whole
previous basis (it grew by one column at every estimate)."""

_FORMAT_4_CONTINUATION = {"slow_chord": False}
"""Continuation options added with format 5, likewise: a slow-subspace model was estimated
afresh at every predictor."""

_FORMAT_4_NEWTON = {"krylov": 0}
"""The ``newton`` continuator's option added with format 5: plain Newton-Picard steps."""

_FORMAT_4_FOLD = {"parity": False, "missed_turns": False}
"""Fold detector options added with format 5, at the values that redo what format 4 did."""

_FORMAT_4_HOPF = {"counted": False, "illinois": False, "precision": 0.0,
                  "real_pairs": False, "bridge": False, "angle_noise": False}
"""Hopf detector options added with format 5, likewise (a sign change of the leading pair's
|mu| - 1 alone, between two points that both have a complex pair and whose sides are both
decided, plain regula falsi, refined to the continuation's tolerance, a frequency's error
from where between the ends alone)."""

_FORMAT_4_FEEDBACK = {"finish": 0.0, "secant_memory": 1, "slow_fallback": False}
"""``feedback`` options added with format 5, likewise: the closed loop alone, Broyden's
rank-one update, a missed placement a design failure."""

_FORMAT_4_POLE_PLACEMENT = {"slow_fallback": False}
"""``pole-placement`` designer option added with format 5, likewise."""


def _format_4(data: Any) -> Any:
    """A config of format 4 or older gets the slow-subspace and detector options that redo
    what it did: its ``slow-subspace`` estimator (named, or the default one chose when it
    named none) kept the whole previous basis at a warm start, its continuation estimated
    a slow model afresh at every predictor (``newton``: plain Newton-Picard steps), its fold
    detector took the sign of det(A - I) and left unreported the turns its tangents missed,
    and its Hopf detector took any sign
    change of the leading pair's |mu| - 1 and refined it by plain regula falsi to the
    continuation's tolerance; a ``feedback`` trace ran the closed loop alone, with Broyden's
    update of a carried model, and a missed pole placement was a design failure (on the
    continuator's default designer and on a chosen ``pole-placement`` one)."""
    if not _arclength_config(data):
        return data
    estimator = _estimator_with(data, ("slow-subspace",), _FORMAT_4_SLOW_SUBSPACE)
    detectors = _detectors_with(data, {"fold": _FORMAT_4_FOLD, "hopf": _FORMAT_4_HOPF})
    continuator = data.get("continuator")
    options = {**_FORMAT_4_CONTINUATION,
               **{"newton": _FORMAT_4_NEWTON, "feedback": _FORMAT_4_FEEDBACK}.get(continuator, {})}
    params = {**options, **(data.get("continuator_params") or {})}
    designer = data.get("designer")
    if continuator == "feedback" and isinstance(designer, dict) and \
            designer.get("name") == "pole-placement":
        designer = {**designer, "params": {**_FORMAT_4_POLE_PLACEMENT,
                                           **(designer.get("params") or {})}}
    return {**data, "estimator": estimator, "detectors": detectors,
            "continuator_params": params, "designer": designer}


_FORMAT_5_CONTINUATION = {"retry_along_tangent": False, "refuse_jumps": False,
                          "detector_retries": False, "max_point_noise": 0.0}
"""Continuation options added with format 6, at the values that redo what format 5 did: a
rejected step was retried along the secant, a jump to another branch accepted, and a
simulator failure in a detector's solve ended the trace; points were accepted however
noisy."""

_FORMAT_5_FOLD = {"relinearize": False}
"""Fold detector option added with format 6, likewise: a noisy fold was located with the
linearizations its bracket's points were made with, at their predictors."""

_PERTURBING_ESTIMATORS = ("finite-difference", "regression", "stability", "slow-subspace")
"""The built-in estimators with the stochastic perturbation rule (and its ``max_step``)."""

_FORMAT_5_ESTIMATOR = {"max_step": 0.0}
"""The perturbation cap added with format 6, at the value that redoes what format 5 did:
none (``factor`` single-realization spreads, however large)."""


def _format_5(data: Any) -> Any:
    """A config of format 5 or older retried a rejected step along the secant, accepted a
    point that jumped to another branch or was unresolved by its noise, stopped at a failure
    in a detector's solve, located a noisy fold with its points' predictor linearizations,
    and perturbed a stochastic model by ``factor``
    single-realization spreads without a cap: its
    continuator and its estimator (named, or the default ``slow-subspace`` it chose when it
    named none) say so explicitly."""
    if not _arclength_config(data):
        return data
    params = {**_FORMAT_5_CONTINUATION, **(data.get("continuator_params") or {})}
    return {**data, "estimator": _estimator_with(data, _PERTURBING_ESTIMATORS,
                                                 _FORMAT_5_ESTIMATOR),
            "detectors": _detectors_with(data, {"fold": _FORMAT_5_FOLD}),
            "continuator_params": params}


_FORMAT_6_CONTINUATION = {"reuse_point_linearizations": False}
"""Continuation option added with format 7, at the value that redoes what format 6 did: a
noisy point was linearized at itself anew each time the fold detector or a retry asked."""


_FORMAT_6_FOLD = {"refine_by_points": False}
"""Fold detector option added with format 7, likewise: a noisy fold stood as refined, however
far a point around it lay beyond it in p."""


_FORMAT_6_FEEDBACK = {"noisy_lqr": False}
"""``feedback`` option added with format 7, likewise: pole placement at the default poles
for stochastic models too."""


def _format_6(data: Any) -> Any:
    """A config of format 6 or older linearized a noisy point at itself each time it was
    asked to, kept a noisy fold as refined, and (``feedback``) designed a stochastic model's
    loop by pole placement, as an exact model's: its continuator and its fold detector say so
    explicitly (its own settings stay)."""
    if not _arclength_config(data):
        return data
    options = {**_FORMAT_6_CONTINUATION,
               **(_FORMAT_6_FEEDBACK if data.get("continuator") == "feedback" else {})}
    return {**data, "continuator_params": {**options,
                                           **(data.get("continuator_params") or {})},
            "detectors": _detectors_with(data, {"fold": _FORMAT_6_FOLD})}
