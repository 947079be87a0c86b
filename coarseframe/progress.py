"""A progress display for traces: an observer printing one line per branch point."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

import numpy as np

from coarseframe.observable import Observable


SHOWN = 4
"""States with more coarse variables than this are summarized on progress lines."""


def summarize_state(names: tuple[str, ...], values: np.ndarray,
                    observable: Observable | None = None) -> str:
    """``theta=0.49`` for a few variables; for many (a discretized profile, say) the
    ``observable`` when one was chosen, else the first two and the last, then the largest
    magnitude and the count, so one line stays one line."""
    if observable is not None:
        more = f" ({len(values)} variables)" if len(values) > 1 else ""
        return f"{observable.label}={observable.value(values):.5g}{more}"
    pairs = [f"{n}={v:.5g}" for n, v in zip(names, values, strict=False)]
    if len(pairs) <= SHOWN:
        return " ".join(pairs)
    return (f"{' '.join(pairs[:2])} ... {pairs[-1]} (max |x| = {np.max(np.abs(values)):.5g}, "
            f"{len(pairs)} variables)")


class Progress:
    """Prints accepted points, rejected steps, folds and the stop reason to ``stream``.

    On a terminal the current line is rewritten in place; elsewhere (logs, CI) each event is
    its own line.
    """

    def __init__(self, parameter: str = "p", names: tuple[str, ...] = ("x",),
                 stream: TextIO | None = None, observable: Observable | None = None) -> None:
        self.parameter, self.names, self.observable = parameter, names, observable
        self.stream = stream or sys.stderr
        self.started = time.perf_counter()
        self.points = 0
        self.rejected = 0
        self.steps = 0
        self._live = bool(getattr(self.stream, "isatty", lambda: False)())

    def _say(self, text: str, *, keep: bool = False) -> None:
        if self._live:
            end = "\n" if keep else ""
            self.stream.write(f"\r\033[K{text}{end}")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def notify(self, topic: str, record: Any) -> None:
        elapsed = time.perf_counter() - self.started
        if topic == "coarse_step":
            self.steps += 1
        elif topic == "branch_point" and record.accepted:
            self.points += 1
            point = record.point
            state = summarize_state(self.names, point.x, self.observable)
            mu = np.max(np.abs(point.multipliers)) if point.eigenvalues.size else float("nan")
            self._say(f"[{elapsed:6.1f} s] point {self.points:3d}: {self.parameter}="
                      f"{point.p:.5g} {state} |mu|={mu:.3f} "
                      f"{'stable' if point.stable else 'unstable'} ({point.coarse_steps} steps, "
                      f"{point.realization_runs} realization-runs"
                      f"{f', {point.events:.3g} events' if point.events else ''})")
        elif topic == "branch_point":
            self.rejected += 1
            self._say(f"[{elapsed:6.1f} s] step {record.step:.3g} rejected: {record.reason}")
        elif topic == "special_point":
            self._say(f"[{elapsed:6.1f} s] {record.kind} at {self.parameter} = {record.p:.6g} ± "
                      f"{record.p_stderr:.2g}", keep=True)
        elif topic == "stop":
            self._say(f"[{elapsed:6.1f} s] stopped ({record.reason}): {record.message}; "
                      f"{self.points} points, {self.rejected} rejected steps, "
                      f"{self.steps} coarse steps in all (the start included)", keep=True)
