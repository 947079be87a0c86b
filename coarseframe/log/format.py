"""What marks an MCAP file as a coarseframe log; shared by the recorder and the reader.

The header's profile is ``coarseframe``, and the first record after the header is a metadata
record named ``coarseframe`` holding the format version. Every channel carries one observer
topic (one of :data:`coarseframe.observe.TOPICS`, or a plugin's own, named as
:func:`coarseframe.observe.check_topic` allows) with JSON messages described by a JSON Schema;
each message's MCAP ``sequence`` field numbers the records 1, 2, 3, ... in the order they were
announced.
"""

from __future__ import annotations

from coarseframe.errors import InputError

MAGIC = b"\x89MCAP0\r\n"
PROFILE = "coarseframe"
FORMAT_RECORD = "coarseframe"
FORMAT_VERSION = 16
"""2: records in coarseframe.results, one field vocabulary, special points; 3: failed coarse
steps recorded, new trace options; 4: the default estimator takes central differences for
stochastic models too; 5: the fold detector reports turns of p the tangents missed, beyond
the noise (``missed_turns``), slow-subspace traces changed (trimmed warm starts, new options),
the Hopf detector's tests and refinement, feedback options for exact models (Newton finish,
multi-secant model), the slow-mode fallback of pole placement, and the hopf detector's
real_pairs, bridge and angle_noise options; 6: retries of a rejected step follow the last
point's tangent (``retry_along_tangent``), jumps to another branch are refused
(``refuse_jumps``), a detector's failed solve is retried (``detector_retries``), unresolved
points refused (``max_point_noise``), noisy folds located on linearizations at their
bracket's points (``relinearize``), the stochastic perturbation is capped (``max_step``);
7: a noisy point linearized at itself keeps that linearization (``reuse_point_linearizations``),
a noisy fold that a point around it overtakes in p is fitted to them (``refine_by_points``),
the ``feedback`` continuator designs a stochastic model's loop by LQR where no designer or
poles are given (``noisy_lqr``), several runs in one log, each from its ``config`` record
(the two-parameter commands' trace and curves, after a ``Command`` record), and a config's
``curve`` (the timestepper is a two-parameter curve's map); 8: a start's ``polish`` (known
points solved by coarse Newton first, on the run's timestepper), and the fold sweep's log:
its branch and local traces as runs, its own records on topic ``sweep``; 9: slow-subspace
Newton traces refine each step by up to 6 Jacobian-vector products (``krylov``), a carried
slow model's diverging iteration gets no fresh retry (``refresh_diverged``), a rejected
step's retries keep the last point's slow model (``slow_retry_chord``), a ``feedback`` loop
on the slow subspace takes Newton-Picard steps (``slow_finish``), the Hopf detector
follows a bracket's pair to its far end (``continued``), one fold per noisy multiplier
crossing (the fold detector's ``one_per_crossing``), noisy points confirmed by a coarse
step at them (``verify_points``); 10: an exact trace's own points on the slow subspace
settle to ``slow_tolerance``, exact folds refined to the fold detector's ``precision``, a
``feedback`` loop whose carried slow model stalls goes on by Krylov-refined steps
(``stall_krylov``), a loop settled with p outside its bounds is no point for a detector either;
11: a noisy fold's error bar adds only the part of its last change that noise does not
explain (``denoised_change``); 12: a ``feedback`` loop on the slow subspace is designed in
commensurate slow coordinates (``commensurate``) and a failed design is redone on fewer modes
(``must_move_fallback``), its first iterate has the Newton-Picard step (``slow_first_step``), and a warm slow basis
grows by its unconverged pairs' residual directions (``expand``); 13: an exact fold that no
extra point can reach refutes the newest point, retried by a shorter step
(``refute_unlocated``), a step over a pair of folds is refused (``refuse_hairpins``), the
jump test judges an exact point's side of 1 only clear of it (``jump_margin``), a
``feedback`` arc without a design is corrected by Newton steps (``newton_fallback``), an
unrefined fold's error bar holds its interpolation's reach (``unrefined_reach``), a closed
branch stops the trace (``stop_closed``, stop reason ``closed``), and the detectors run before a point is accepted; 14: an exact step is controlled by the angle between its ends' tangents (``turn_between_tangents``), a step keeps its physical length when the scales shrink (``keep_step_length``), and a detector's extra points stay inside their bracket (``inner_points``); 15: an exact step over several crossings of one kind is separated into pieces with one each by the fold, Hopf and flip detectors (``separate``); 16: an exact iterate outside the bounds is moved onto them (``project_bounds``), a deterministic stencil at a bound is one-sided at the point (``at_bounds``), a coordinate's perturbation and an exact iterate's floor are relative to no more than its bounds' width (``within_bounds``, ``floor_within_bounds``), a noisy trace within its noise of p_range's end has reached it (``end_within_noise``), a branch heading out of the box stops with left_bounds (``edge_of_box``), a turn across which the real multipliers above 1 changed in number is no jump (``jump_counted``), and a separated step is halved into single events (``single_events``) (see :mod:`coarseframe.log.upgrade` for reading older versions)."""
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"


def schema_name(topic: str) -> str:
    """Name of the schema of a topic's channel (what Foxglove shows as its datatype)."""
    return f"coarseframe.{topic}"


class LogError(InputError):
    """A log that cannot be written, or a file that is not a readable coarseframe log."""


class LogWriteFailed(BaseException):
    """A log that became unwritable (disk full, file size limit) during a run whose recorder was
    told to stop the run then (``Recorder(..., stop_run_on_failure=True)``, as the CLI does).

    A :class:`BaseException`, like :class:`KeyboardInterrupt`: observers' failures are kept
    from the run by ``except Exception``, and this one must get through to end it, since going
    on would simulate for a log that can no longer hold the results.
    """

    def __init__(self, path: str, error: str, flushed: int, written: int) -> None:
        super().__init__(f"writing log {path!r} failed: {error}")
        self.path = path
        self.error = error
        self.flushed = flushed
        """Records on disk (readable) when the failure happened."""
        self.written = written
