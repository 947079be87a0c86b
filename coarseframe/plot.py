"""Figures of a traced branch and of one closed-loop run (the paper's Figs. 1-4), as PNGs.

matplotlib is imported inside the functions and figures are built without pyplot, on an Agg
canvas: importing coarseframe stays cheap, and no display or global figure state is involved.
Colours mean the same in every figure: blue = stable, red = unstable, black = fold.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coarseframe.errors import InputError, check_range
from coarseframe.observable import Observable, default_names
from coarseframe.results import Branch, SpecialPoint

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from coarseframe.results import LoopIteration

log = logging.getLogger(__name__)

Array = NDArray[np.float64]
Reference = Branch | tuple[ArrayLike, ArrayLike]

DPI = 150
STABLE, UNSTABLE, FOLD, REFERENCE = "#1f77b4", "#d62728", "black", "0.55"
LABEL_SIZE, TICK_SIZE, TITLE_SIZE, NOTE_SIZE = 11, 10, 12, 9.5

HAIRPIN = 0.05
"""A fold whose coarse value lies within this fraction of the branch's vertical span from the
branch's top (or bottom) is a hairpin: at full scale its arm is thinner than the markers."""

_GREEK = {name: chr(code) for name, code in (
    ("alpha", 0x3B1), ("beta", 0x3B2), ("gamma", 0x3B3), ("delta", 0x3B4), ("epsilon", 0x3B5),
    ("eta", 0x3B7), ("theta", 0x3B8), ("kappa", 0x3BA), ("lambda", 0x3BB), ("mu", 0x3BC),
    ("nu", 0x3BD), ("xi", 0x3BE), ("rho", 0x3C1), ("sigma", 0x3C3), ("tau", 0x3C4),
    ("phi", 0x3C6), ("chi", 0x3C7), ("psi", 0x3C8), ("omega", 0x3C9))}


def display_name(name: str) -> str:
    """A variable name as an axis shows it: a spelled-out Greek letter ("theta") becomes the
    letter (θ); any other name is shown unchanged."""
    return _GREEK.get(name, name)


def estimate_text(value: float, stderr: float) -> str:
    """``26.02 ± 0.05``: the value rounded at its standard error's first significant digit
    (two digits when that digit is 1). Six significant digits when there is no error, or when
    it is smaller than that (``26.0204 ± 7e-13``, a deterministic model's)."""
    if not (math.isfinite(stderr) and stderr > 0):
        return f"{value:.6g}"
    if stderr < 1e-6 * abs(value):
        return f"{value:.6g} ± {stderr:.0e}"
    exponent = math.floor(math.log10(stderr))
    significant = 2 if stderr / 10.0**exponent < 2 else 1
    decimals = max(significant - 1 - exponent, 0)
    return f"{value:.{decimals}f} ± {stderr:.{decimals}f}"


class _FoldView(NamedTuple):
    p: float
    x: float
    p_err: float
    after: int


class _BranchView(NamedTuple):
    """One coarse component of a branch, as plain arrays."""

    p: Array
    x: Array
    p_err: Array
    x_err: Array
    stable: NDArray[np.bool_]
    folds: tuple[_FoldView, ...]

    @classmethod
    def of(cls, branch: Branch, observable: Observable) -> _BranchView:
        pts = branch.points
        m = len(pts[0].x)
        folds = tuple(_FoldView(f.p, observable.value(f.x), _finite(f.p_stderr), f.after)
                      for f in branch.folds)
        return cls(p=np.array([pt.p for pt in pts]),
                   x=np.array([observable.value(pt.x) for pt in pts]),
                   p_err=np.array([_finite(pt.p_stderr) for pt in pts]),
                   x_err=np.array([_finite(observable.stderr(pt.x, pt.x_stderr,
                                                             pt.z_covariance[:m, :m]))
                                   for pt in pts]),
                   stable=np.array([pt.stable for pt in pts]), folds=folds)


def _finite(value: float) -> float:
    """An error bar length: NaN (a single realization) draws as no bar."""
    return float(value) if math.isfinite(value) else 0.0


# ---------------------------------------------------------------- figure plumbing


def _new_figure(width: float, height: float) -> Figure:
    """A pyplot-free figure on an Agg canvas, laid out by the constrained layout engine."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _style(ax: Axes, xlabel: str | None, ylabel: str) -> None:
    if xlabel is not None:
        ax.set_xlabel(xlabel, fontsize=LABEL_SIZE)
    ax.set_ylabel(ylabel, fontsize=LABEL_SIZE)
    ax.tick_params(labelsize=TICK_SIZE)
    from matplotlib.ticker import ScalarFormatter

    for axis in (ax.xaxis, ax.yaxis):  # "3.9617", not "+3.96" and "1.7e-4" apart
        formatter = axis.get_major_formatter()
        if isinstance(formatter, ScalarFormatter):
            formatter.set_useOffset(False)
    ax.grid(True, color="0.88", linewidth=0.6)
    ax.set_axisbelow(True)


def _legend(fig: Figure, ax: Axes, handles: list[Any], own_figure: bool) -> None:
    """Below the panels for our own figures (it can never hide data); inside a given axes."""
    if own_figure:
        columns = len(handles) if len(handles) <= 4 else math.ceil(len(handles) / 2)
        fig.legend(handles=handles, loc="outside lower center", ncols=columns,
                   fontsize=NOTE_SIZE, frameon=False)
    else:
        ax.legend(handles=handles, loc="best", fontsize=NOTE_SIZE)


def _figure_with(ax: Axes | None, width: float, height: float) -> tuple[Figure, Axes]:
    """The figure of ``ax``, or a new one of that size with one axes when ``ax`` is None."""
    if ax is None:
        fig = _new_figure(width, height)
        return fig, fig.subplots()
    return ax.figure, ax


def _proxy(**style: Any) -> Line2D:
    from matplotlib.lines import Line2D

    return Line2D([], [], **style)


def _stability_markers(ax: Axes, u: Array, values: Array, stable: NDArray[np.bool_]) -> None:
    """Filled markers for stable points, open ones for unstable points."""
    for s in (True, False):
        colour = STABLE if s else UNSTABLE
        ax.plot(u[stable == s], values[stable == s], ls="none", marker="o", ms=4.5,
                color=colour, mfc=colour if s else "white", mew=1.1, zorder=4,
                gid="stable points" if s else "unstable points")


def _stability_proxies(stable: NDArray[np.bool_], prefix: str, lines: bool) -> list[Line2D]:
    """Legend entries for the stability classes present (solid / dashed when ``lines``)."""
    return [_proxy(color=STABLE if s else UNSTABLE, marker="o", ms=5,
                   ls=("-" if s else "--") if lines else "none", mfc=STABLE if s else "white",
                   label=prefix + ("stable" if s else "unstable"))
            for s in (True, False) if (stable == s).any()]


def _limits(values: Array, errors: Array, pad: float = 0.05) -> tuple[float, float]:
    lo, hi = float(np.min(values - errors)), float(np.max(values + errors))
    span = hi - lo if hi > lo else max(abs(hi), 1.0) * 0.1
    return lo - pad * span, hi + pad * span


def png_path(path: str | Path) -> Path:
    """``path`` as a Path if it names a PNG file (checked before a run, not after it)."""
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise InputError(f"path = {str(path)!r} must end in .png")
    return target


def png_argument(text: str) -> str:
    """argparse type for ``--plot FILE.png`` options: refused before the run, not after."""
    import argparse

    try:
        return str(png_path(text))
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG (dpi 150, tight bounding box), creating parent directories, and
    close it if pyplot manages it."""
    target = png_path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=DPI, bbox_inches="tight")
    if getattr(fig.canvas, "manager", None) is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)
    log.debug("wrote %s", target)
    return target


# ---------------------------------------------------------------- label placement

_DIRECTIONS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1))
_DISTANCES = (16.0, 30.0, 48.0, 72.0, 100.0)  # points from the labelled spot


def _densify(xy: Array, step: float = 4.0) -> Array:
    """Points every ``step`` pixels along a display-space polyline, so boxes see its segments."""
    if len(xy) < 2:
        return xy
    pieces = [xy[:1]]
    for a, b in zip(xy[:-1], xy[1:], strict=True):
        count = max(int(np.hypot(*(b - a)) / step), 1)
        pieces.append(a + np.outer(np.arange(1, count + 1) / count, b - a))
    return np.vstack(pieces)


class _Labeller:
    """Places annotations in the first free spot near their target: inside the axes, off the
    data and off each other. Call after everything else is drawn and limits are final."""

    def __init__(self, ax: Axes, curves: Sequence[Array]) -> None:
        self.ax = ax
        ax.figure.draw_without_rendering()  # fixes the layout, so display positions are final
        shown = [c[np.all(np.isfinite(c), axis=1)] for c in curves]
        self.obstacles = np.vstack([_densify(ax.transData.transform(c)) for c in shown if len(c)]
                                   or [np.empty((0, 2))])
        self.taken: list[Any] = []

    def place(self, text: str, xy: tuple[float, float]) -> None:
        """Annotate ``xy`` with ``text`` at the nearest candidate offset with the best score."""
        frame = self.ax.get_window_extent()
        offsets = [(d * dx / math.hypot(dx, dy), d * dy / math.hypot(dx, dy))
                   for d in _DISTANCES for dx, dy in _DIRECTIONS]
        chosen, best = offsets[0], math.inf
        for offset in offsets:
            probe = self._annotate(text, xy, offset)
            score = self._score(probe.get_window_extent().padded(6), frame)
            probe.remove()
            if score < best:
                chosen, best = offset, score
            if score == 0:
                break
        label = self._annotate(
            text, xy, chosen, zorder=6,
            bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "0.6", "alpha": 0.9},
            arrowprops={"arrowstyle": "-", "color": "0.35", "lw": 0.8, "shrinkB": 4})
        label.set_in_layout(False)
        self.taken.append(label.get_window_extent().padded(4))

    def _annotate(self, text: str, xy: tuple[float, float], offset: tuple[float, float],
                  **style: Any) -> Any:
        """The text ``offset`` points from ``xy``, aligned on the side facing ``xy``."""
        dx, dy = offset
        ha = "right" if dx < 0 else "left" if dx > 0 else "center"
        va = "top" if dy < 0 else "bottom" if dy > 0 else "center"
        return self.ax.annotate(text, xy, xytext=offset, textcoords="offset points", ha=ha,
                                va=va, fontsize=NOTE_SIZE, **style)

    def _score(self, box: Any, frame: Any) -> float:
        inside = (box.x0 >= frame.x0 and box.x1 <= frame.x1 and box.y0 >= frame.y0
                  and box.y1 <= frame.y1)
        pts = self.obstacles
        hits = np.count_nonzero((pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1)
                                & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1))
        clashes = sum(box.overlaps(other) for other in self.taken)
        return (0 if inside else 10_000) + 1_000 * clashes + hits


# ---------------------------------------------------------------- Fig. 1: the branch


def _stability_runs(view: _BranchView) -> list[tuple[bool, Array]]:
    """The branch as (p, x) polylines of equal stability. Neighbouring runs share their end
    vertex (the fold between them if one was located there, else the midpoint), so the curve
    has no gaps and each segment's style follows the points it joins."""
    fold_at = {f.after: np.array([f.p, f.x]) for f in view.folds}
    pts = np.column_stack([view.p, view.x])
    runs: list[tuple[bool, Array]] = []
    current, vertices = bool(view.stable[0]), [pts[0]]
    for i in range(len(pts) - 1):
        between = fold_at.get(i)
        if view.stable[i + 1] == current:
            vertices += [between, pts[i + 1]] if between is not None else [pts[i + 1]]
            continue
        split = between if between is not None else (pts[i] + pts[i + 1]) / 2
        runs.append((current, np.array(vertices + [split])))
        current, vertices = bool(view.stable[i + 1]), [split, pts[i + 1]]
    runs.append((current, np.array(vertices)))
    return runs


def _reference_curve(reference: Reference | None, observable: Observable) -> Array | None:
    """The reference as an (n, 2) array of (p, observable)."""
    if reference is None:
        return None
    if isinstance(reference, Branch):
        return np.column_stack([reference.p, [observable.value(x) for x in reference.x]])
    p, x = (np.asarray(v, dtype=np.float64) for v in reference)
    if p.ndim != 1 or p.shape != x.shape:
        raise InputError(f"reference must be a Branch or two 1-D arrays (p, x) of equal length, "
                         f"got shapes {p.shape} and {x.shape}")
    return np.column_stack([p, x])


def _hairpin_window(view: _BranchView) -> tuple[float, float] | None:
    """The x-window around the hairpin folds (see :data:`HAIRPIN`), or None if there are none.

    Each hairpin's arm, of thickness d between the fold and the branch's extreme, is shown with
    2 d of the branch beyond the fold and d of room past the extreme."""
    top, bottom = float(view.x.max()), float(view.x.min())
    span = top - bottom
    windows = []
    for fold in view.folds:
        for extreme, sign in ((top, 1.0), (bottom, -1.0)):
            depth = abs(extreme - fold.x)
            if span > 0 and depth < HAIRPIN * span:
                depth = max(depth, 3 * float(view.x_err.max()), 1e-3 * span)
                windows.append(sorted((fold.x - 2 * sign * depth, extreme + sign * depth)))
    if not windows:
        return None
    lo, hi = min(w[0] for w in windows), max(w[1] for w in windows)
    return (lo, hi) if hi - lo < 0.5 * span else None


def _zoom_window(view: _BranchView, zoom: tuple[float, float] | Literal["auto"] | None,
                 own_figure: bool) -> tuple[float, float] | None:
    if zoom is None:
        return None
    if isinstance(zoom, str):
        if zoom != "auto":
            raise InputError(f"zoom = {zoom!r} must be None, 'auto' or a pair (lo, hi)")
        return _hairpin_window(view) if own_figure else None
    lo, hi = (float(v) for v in zoom)
    if not lo < hi:
        raise InputError(f"zoom = {zoom!r} must be a pair (lo, hi) with lo < hi")
    if not own_figure:
        raise InputError("zoom needs a panel of its own: pass ax=None or zoom=None")
    return lo, hi


def _draw_branch(ax: Axes, view: _BranchView, ref: Array | None) -> list[Array]:
    """Reference, runs, points, error bars and fold markers; returns the drawn curves."""
    curves = []
    if ref is not None:
        ax.plot(ref[:, 0], ref[:, 1], color=REFERENCE, lw=1.0, zorder=1, gid="reference")
        curves.append(ref)
    for stable, run in _stability_runs(view):
        ax.plot(run[:, 0], run[:, 1], color=STABLE if stable else UNSTABLE,
                ls="-" if stable else "--", lw=1.6, zorder=2,
                gid="stable" if stable else "unstable")
        curves.append(run)
    if np.any(view.x_err > 0) or np.any(view.p_err > 0):
        for stable in (True, False):
            where = view.stable == stable
            ax.errorbar(view.p[where], view.x[where], xerr=view.p_err[where],
                        yerr=view.x_err[where], fmt="none", elinewidth=0.8, capsize=1.5,
                        ecolor=STABLE if stable else UNSTABLE, alpha=0.7, zorder=3)
    _stability_markers(ax, view.p, view.x, view.stable)
    if view.folds:
        fp = np.array([f.p for f in view.folds])
        fx = np.array([f.x for f in view.folds])
        fold_err = np.array([f.p_err for f in view.folds])
        if np.any(fold_err > 0):
            marks = ax.errorbar(fp, fx, xerr=fold_err, fmt="D", ms=7, color=FOLD,
                                elinewidth=1.2, capsize=3, zorder=5).lines[0]
        else:
            (marks,) = ax.plot(fp, fx, ls="none", marker="D", ms=7, color=FOLD, zorder=5)
        marks.set_gid("fold")
        curves.append(np.column_stack([fp, fx]))
    return curves


def plot_branch(branch: Branch, *, observable: Observable | str | int = 0,
                coarse_names: Sequence[str] | None = None, reference: Reference | None = None,
                reference_label: str = "mean field (ODE)",
                zoom: tuple[float, float] | Literal["auto"] | None = "auto",
                ax: Axes | None = None) -> Figure:
    """The bifurcation diagram (paper Fig. 1): an observable of the state against the parameter.

    ``observable`` is a variable (by name among ``coarse_names``, default ``x`` or ``x[i]``,
    or by index) or a summary such as ``max`` or ``norm:x2`` (:mod:`coarseframe.observable`);
    a reference Branch is drawn through the same observable.

    Stable points are filled markers on a solid line, unstable ones open markers on a dashed
    line; error bars show the points' standard errors; folds are black diamonds with their
    parameter's error bar and a label. ``reference`` (a Branch, or arrays (p, x)) is drawn as a
    thin grey curve; the axes' limits follow ``branch``, not the reference.

    ``zoom=(lo, hi)`` adds a panel below showing x in [lo, hi] (marked by a dotted box on the
    main panel). ``zoom="auto"`` (the default) does so only around hairpin folds (see
    :data:`HAIRPIN`), such as the NO model's upper fold, where x moves by 0.01 while p moves by
    26. A zoom panel needs a figure of its own, so with a given ``ax`` "auto" means no zoom.
    """
    if not branch.points:
        raise InputError("branch has no points to plot")
    m = len(branch.points[0].x)
    chosen = observable if isinstance(observable, Observable) else Observable.parse(
        observable, coarse_names or default_names(m))
    view = _BranchView.of(branch, chosen)
    ref = _reference_curve(reference, chosen)
    own_figure = ax is None
    window = _zoom_window(view, zoom, own_figure)
    if ax is None:
        fig = _new_figure(7.5, 8.5 if window else 5.6)
        if window:
            ax, detail = fig.subplots(2, 1, gridspec_kw={"height_ratios": (2, 1)})
        else:
            ax, detail = fig.subplots(), None
    else:
        fig, detail = ax.figure, None
    name = display_name(chosen.label)
    parameter = display_name(branch.parameter)

    panels = [(ax, _draw_branch(ax, view, ref))]
    ax.set_xlim(*_limits(np.concatenate([view.p, [f.p for f in view.folds]]),
                         np.concatenate([view.p_err, [f.p_err for f in view.folds]])))
    ax.set_ylim(*_limits(view.x, view.x_err))
    _style(ax, None if detail else parameter, name)
    title = branch.model + (f" ({branch.continuator} continuation)" if branch.continuator else "")
    ax.set_title(title, fontsize=TITLE_SIZE)
    if detail is not None and window is not None:
        panels.append((detail, _draw_branch(detail, view, ref)))
        inside = (view.x >= window[0]) & (view.x <= window[1])
        folds_in = [f for f in view.folds if window[0] <= f.x <= window[1]]
        p_in = np.concatenate([view.p[inside], [f.p for f in folds_in]])
        err_in = np.concatenate([view.p_err[inside], [f.p_err for f in folds_in]])
        p_lo, p_hi = _limits(p_in, err_in) if len(p_in) else ax.get_xlim()
        detail.set_xlim(p_lo, p_hi)
        detail.set_ylim(*window)
        _style(detail, parameter, name)
        detail.set_title(f"detail: {name} in [{window[0]:.4g}, {window[1]:.4g}]",
                         fontsize=NOTE_SIZE)
        _mark_window(ax, (p_lo, p_hi), window)

    handles = _stability_proxies(view.stable, "", lines=True)
    if view.folds:
        handles.append(_proxy(color=FOLD, ls="none", marker="D", ms=6, label="fold"))
    if ref is not None:
        handles.append(_proxy(color=REFERENCE, lw=1.0, label=reference_label))
    _legend(fig, ax, handles, own_figure)

    for panel, curves in panels:
        labeller = _Labeller(panel, curves)
        lo, hi = panel.get_ylim()
        for fold in view.folds:
            if lo <= fold.x <= hi:
                labeller.place(f"fold {parameter} = {estimate_text(fold.p, fold.p_err)}",
                               (fold.p, fold.x))
    return fig


def _mark_window(ax: Axes, p_range: tuple[float, float], x_range: tuple[float, float]) -> None:
    from matplotlib.patches import Rectangle

    (p_lo, p_hi), (x_lo, x_hi) = p_range, x_range
    ax.add_patch(Rectangle((p_lo, x_lo), p_hi - p_lo, x_hi - x_lo, fill=False, ls=":",
                           ec="0.3", lw=1.0, zorder=1, gid="zoom window"))


# ---------------------------------------------------------------- Fig. 2: multipliers


def _positions(branch: Branch, along: str) -> Array:
    """Where each point sits on the horizontal axis: its index, or the cumulative arclength
    with every coordinate scaled by its range over the branch (so x and p count alike)."""
    n = len(branch.points)
    if along == "index":
        return np.arange(n, dtype=np.float64)
    z = np.column_stack([branch.x, branch.p])
    span = np.ptp(z, axis=0)
    z = z / np.where(span > 0, span, 1.0)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(z, axis=0), axis=1))])


def _fold_position(branch: Branch, positions: Array, fold_index: int) -> float:
    """A fold's place between its neighbours, in proportion to its distance from each."""
    fold = branch.folds[fold_index]
    z = np.column_stack([branch.x, branch.p])
    span = np.ptp(z, axis=0)
    scale = np.where(span > 0, span, 1.0)
    here = np.append(fold.x, fold.p) / scale
    i = fold.after
    if not 0 <= i < len(positions) - 1:
        return float(positions[np.argmin(np.linalg.norm(z / scale - here, axis=1))])
    before, after = (np.linalg.norm(z[j] / scale - here) for j in (i, i + 1))
    t = before / (before + after) if before + after > 0 else 0.5
    return float(positions[i] + t * (positions[i + 1] - positions[i]))


def _compress(ax: Axes, values: Array) -> None:
    """A symmetric-log scale when a few fast points would flatten the rest into a line; it is
    linear up to the power of ten above the median size, so the points near the boundary keep
    a linear scale."""
    from matplotlib.ticker import FuncFormatter

    sizes = np.abs(values[np.isfinite(values) & (values != 0)])
    if len(sizes) and sizes.max() > 10 * np.median(sizes):
        linear = 10.0 ** math.ceil(math.log10(float(np.median(sizes))))
        ax.set_yscale("symlog", linthresh=linear)
        minus = "\u2212"
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}".replace("-", minus)))
        finite = values[np.isfinite(values)]
        scale = ax.yaxis.get_transform()  # pad in the scale's own units, or the ends touch
        lo, hi = scale.transform(np.array([min(finite.min(), 0.0), max(finite.max(), 0.0)]))
        ax.set_ylim(*scale.inverted().transform(np.array([lo, hi]) + np.array([-1, 1])
                                                * 0.05 * (hi - lo)))


def plot_eigenvalues(branch: Branch, *, horizon: float | None = None,
                     along: Literal["arclength", "index"] = "arclength",
                     ax: Axes | None = None) -> Figure:
    """The multipliers along the branch (paper Fig. 2): per point the largest |mu| (filled
    blue = stable, open red = unstable) and the real part of that multiplier, against the
    scaled arclength (or the point index), with the stability boundary |mu| = 1 and the folds
    as dotted vertical lines. With ``horizon`` T, a second panel shows the continuous-time
    rate log|mu|/T (zero is the boundary; symmetric-log scale when the fastest points would
    flatten the rest); it needs a figure of its own, so not with ``ax``.
    """
    if not branch.points:
        raise InputError("branch has no points to plot")
    if along not in ("arclength", "index"):
        raise InputError(f"along = {along!r} must be 'arclength' or 'index'")
    if horizon is not None:
        check_range("horizon", horizon, 0.0, math.inf, lo_open=True, hi_open=True)
        if ax is not None:
            raise InputError("horizon needs a panel of its own: pass ax=None or horizon=None")
    own_figure = ax is None
    if ax is None:
        fig = _new_figure(7.5, 7.5 if horizon else 5.0)
        if horizon:
            ax, rate_ax = fig.subplots(2, 1, sharex=True)
        else:
            ax, rate_ax = fig.subplots(), None
    else:
        fig, rate_ax = ax.figure, None

    u = _positions(branch, along)
    dominant = np.array([pt.multipliers[np.argmax(np.abs(pt.multipliers))]
                         if len(pt.multipliers) else np.nan for pt in branch.points])
    modulus, stable = np.abs(dominant), np.array([pt.stable for pt in branch.points])
    xlabel = "arclength along the branch (x, p scaled to unit range)" if along == "arclength" \
        else "branch point"

    panels: list[tuple[Axes, Array, float, str]] = [(ax, modulus, 1.0, "multiplier μ")]
    if rate_ax is not None and horizon is not None:
        with np.errstate(divide="ignore"):
            rate = np.log(modulus) / horizon
        panels.append((rate_ax, rate, 0.0, f"rate log|μ|/T  (T = {horizon:g})"))
    for panel, values, boundary, ylabel in panels:
        panel.plot(u, values, color="0.7", lw=0.9, zorder=1)
        _stability_markers(panel, u, values, stable)
        panel.axhline(boundary, color="black", lw=1.0, zorder=2, gid="boundary")
        for index in range(len(branch.folds)):
            panel.axvline(_fold_position(branch, u, index), color=FOLD, ls=":", lw=1.2,
                          zorder=2, gid="fold")
        _style(panel, xlabel if panel is panels[-1][0] else None, ylabel)
    if rate_ax is not None:
        _compress(rate_ax, panels[-1][1])
    ax.plot(u, dominant.real, ls="none", marker="+", ms=6, color="black", mew=0.9, zorder=4,
            gid="real part")
    ax.set_title(f"{branch.model}: multipliers of the coarse Jacobian", fontsize=TITLE_SIZE)

    handles = _stability_proxies(stable, "|μ| max, ", lines=False)
    handles += [_proxy(color="black", ls="none", marker="+", ms=6, label="Re μ"),
                _proxy(color="black", lw=1.0, label="stability boundary")]
    if branch.folds:
        handles.append(_proxy(color=FOLD, ls=":", lw=1.2, label="fold"))
    _legend(fig, ax, handles, own_figure)
    return fig


# ---------------------------------------------------------------- Figs. 3-4: transients


def plot_transients(history: Sequence[LoopIteration], *, parameter: str = "p",
                    coarse_names: Sequence[str] = ("x",), coarse_index: int = 0,
                    target: tuple[ArrayLike, float] | None = None) -> Figure:
    """One closed-loop run (paper Figs. 3-4): (a) x(k) with the coarse step's result
    Phi_T(x(k), p(k)) ± its standard error drawn at k + 1 (in the feedback loop that is
    x(k + 1)), (b) p(k), (c) the phase portrait x against p from start to end, coloured by k.
    ``target`` (x*, p*) is drawn as dashed lines and a cross."""
    if not history:
        raise InputError("history has no iterations to plot")
    check_range("coarse_index", coarse_index, 0, len(history[0].x) - 1)
    name = display_name(coarse_names[coarse_index] if coarse_index < len(coarse_names)
                        else f"x[{coarse_index}]")
    par = display_name(parameter)
    k = np.array([it.k for it in history], dtype=np.float64)
    x = np.array([it.x[coarse_index] for it in history])
    p = np.array([it.p for it in history])
    mean = np.array([it.mean[coarse_index] for it in history])
    stderr = np.array([_finite(it.stderr[coarse_index]) for it in history])
    x_star = p_star = None
    if target is not None:  # x* may be the whole coarse state or just the plotted component
        x_star = float(np.ravel(target[0])[coarse_index if np.size(target[0]) > 1 else 0])
        p_star = float(target[1])

    from matplotlib.ticker import MaxNLocator

    fig = _new_figure(11.5, 6.0)
    axes = fig.subplot_mosaic([["x", "phase"], ["p", "phase"]], width_ratios=(1.15, 1))
    ax_x, ax_p, ax_phase = axes["x"], axes["p"], axes["phase"]
    ax_p.sharex(ax_x)

    ax_x.plot(k, x, color=STABLE, marker="o", ms=3, lw=1.2, zorder=3, gid="x")
    ax_x.errorbar(k + 1, mean, yerr=stderr, fmt="s", ms=6, mfc="none", color="#ff7f0e",
                  elinewidth=1.0, capsize=2.5, zorder=2)
    ax_p.plot(k, p, color="#2ca02c", marker="o", ms=4, lw=1.2, zorder=3, gid="p")
    if x_star is not None and p_star is not None:
        ax_x.axhline(x_star, color="black", ls="--", lw=0.9, zorder=1)
        ax_p.axhline(p_star, color="black", ls="--", lw=0.9, zorder=1)
    ax_x.tick_params(labelbottom=False)
    _style(ax_x, None, f"{name}(k)")
    _style(ax_p, "iteration k", f"{par}(k)")
    ax_x.set_title(f"(a) coarse state {name}", fontsize=TITLE_SIZE)
    ax_p.set_title(f"(b) control action {par}", fontsize=TITLE_SIZE)

    ax_phase.plot(p, x, color="0.65", lw=1.0, zorder=1)
    points = ax_phase.scatter(p, x, c=k, cmap="viridis", s=22, zorder=2)
    for j in range(min(len(k) - 1, 6)):
        ax_phase.annotate("", xy=(p[j + 1], x[j + 1]), xytext=(p[j], x[j]), zorder=3,
                          arrowprops={"arrowstyle": "->", "color": "0.3", "lw": 1.0,
                                      "shrinkA": 4, "shrinkB": 4})
    ax_phase.plot(p[0], x[0], ls="none", marker="o", ms=11, mfc="none", mec="black", mew=1.5,
                  zorder=4, gid="start")
    ax_phase.plot(p[-1], x[-1], ls="none", marker="s", ms=11, mfc="none", mec="black", mew=1.5,
                  zorder=4, gid="end")
    if x_star is not None and p_star is not None:
        ax_phase.plot(p_star, x_star, ls="none", marker="x", ms=12, color=UNSTABLE, mew=2.2,
                      zorder=5, gid="target")
    fig.colorbar(points, ax=ax_phase, label="iteration k", pad=0.02).ax.tick_params(
        labelsize=TICK_SIZE)
    _style(ax_phase, par, name)
    ax_phase.xaxis.set_major_locator(MaxNLocator(nbins=5))  # long labels of a narrow p range
    ax_phase.set_title(f"(c) phase portrait {name}–{par}", fontsize=TITLE_SIZE)

    handles = [_proxy(color=STABLE, marker="o", ms=4, label=f"{name}(k)"),
               _proxy(color="#ff7f0e", ls="none", marker="s", mfc="none", ms=5,
                      label=f"Φ$_T$({name}(k), {par}(k)) ± s.e., at k + 1"),
               _proxy(color="#2ca02c", marker="o", ms=4, label=f"{par}(k)"),
               _proxy(ls="none", marker="o", ms=9, mfc="none", mec="black", label="start"),
               _proxy(ls="none", marker="s", ms=9, mfc="none", mec="black", label="end")]
    if target is not None:
        handles.append(_proxy(color=UNSTABLE, ls="none", marker="x", ms=9, mew=2,
                              label=f"target ({name}*, {par}*)"))
    _legend(fig, ax_x, handles, own_figure=True)
    return fig


HOPF, NEUTRAL = "#9467bd", "0.6"
_CODIM2_MARKERS = {"cusp": ("^", "cusp"), "bogdanov-takens": ("s", "BT")}


def _curve_line(curve: Branch, frequency: ArrayLike | None = None
                ) -> list[tuple[bool, Array]]:
    """The curve's (p1, p2) polyline, cut into runs that oscillate or not (``frequency``
    finite or NaN at the points; all oscillate without one), with its special points put in
    between the points they lie between: the line passes through its markers, and a Hopf
    curve turns into a neutral saddle at its Bogdanov-Takens point, not at the next point."""
    finite = (np.isfinite(np.asarray(frequency, dtype=float)) if frequency is not None
              else np.ones(len(curve.points), dtype=bool))
    inserted: dict[int, list[SpecialPoint]] = {}
    for sp in curve.special_points:
        if sp.kind in _CODIM2_MARKERS and len(sp.x) and 0 <= sp.after < len(curve.points) - 1:
            inserted.setdefault(sp.after, []).append(sp)
    vertices: list[tuple[float, float, str]] = []  # state: hopf, neutral or boundary
    for k, point in enumerate(curve.points):
        vertices.append((float(point.x[-1]), float(point.p),
                         "hopf" if finite[k] else "neutral"))
        for sp in inserted.get(k, []):
            state = "boundary" if finite[k] != finite[k + 1] else vertices[-1][2]
            vertices.append((float(sp.x[-1]), float(sp.p), state))
    runs: list[tuple[bool, list[tuple[float, float]]]] = []
    for a, b in zip(vertices, vertices[1:], strict=False):
        oscillating = "hopf" in (a[2], b[2]) or a[2] == b[2] == "boundary"
        if runs and runs[-1][0] == oscillating:
            runs[-1][1].append(b[:2])
        else:
            runs.append((oscillating, [a[:2], b[:2]]))
    if not runs and vertices:
        runs.append((vertices[0][2] != "neutral", [vertices[0][:2]]))
    return [(flag, np.array(xy)) for flag, xy in runs]


def plot_two_parameter(hopf_curves: Sequence[Branch] = (), fold_curves: Sequence[Branch] = (),
                       *, hopf_frequencies: Sequence[ArrayLike] = (), first: str = "p1",
                       title: str = "", ax: Axes | None = None) -> Figure:
    """The two-parameter diagram: the curves' first parameter (the last coordinate of their
    points' x) across, the second (their p) up; fold curves black, Hopf curves purple, and the
    neutral-saddle continuation of a Hopf curve past its Bogdanov-Takens point (where its
    ``hopf_frequencies`` are NaN) dotted grey; cusps and BT points marked and labelled with
    both parameters."""
    curves = [*hopf_curves, *fold_curves]
    if not curves or not any(c.points for c in curves):
        raise InputError("no curve points to plot")
    if hopf_frequencies and len(hopf_frequencies) != len(hopf_curves):
        raise InputError(f"hopf_frequencies: {len(hopf_frequencies)} arrays for "
                         f"{len(hopf_curves)} Hopf curves; give one per curve or none")
    own_figure = ax is None
    fig, ax = _figure_with(ax, 7.5, 5.8)
    drawn: list[Array] = []
    styles = {True: {"color": HOPF, "lw": 1.8}, False: {"color": NEUTRAL, "lw": 1.4, "ls": ":"}}
    for index, curve in enumerate(hopf_curves):
        frequency = hopf_frequencies[index] if hopf_frequencies else None
        for oscillating, xy in _curve_line(curve, frequency):
            ax.plot(xy[:, 0], xy[:, 1], **styles[oscillating])
            drawn.append(xy)
    for curve in fold_curves:
        for _, xy in _curve_line(curve):
            ax.plot(xy[:, 0], xy[:, 1], color=FOLD, lw=1.4)
            drawn.append(xy)
    second = display_name(curves[0].parameter)
    name = display_name(first)
    _style(ax, name, second)
    ax.set_title(title or f"{curves[0].model}: fold and Hopf curves", fontsize=TITLE_SIZE)
    handles = []
    if hopf_curves:
        handles.append(_proxy(color=HOPF, lw=1.8, label="Hopf"))
        if hopf_frequencies and any(np.any(~np.isfinite(np.asarray(f, dtype=float)))
                                    for f in hopf_frequencies):
            handles.append(_proxy(color=NEUTRAL, lw=1.4, ls=":", label="neutral saddle"))
    if fold_curves:
        handles.append(_proxy(color=FOLD, lw=1.4, label="fold"))
    labeller = _Labeller(ax, drawn)
    every = np.vstack(drawn)
    span = np.maximum(np.ptp(every, axis=0), np.finfo(np.float64).tiny)
    seen: list[tuple[str, float, float]] = []
    for curve in curves:
        for special in curve.special_points:
            if special.kind not in _CODIM2_MARKERS or len(special.x) == 0:
                continue
            where = (float(special.x[-1]), float(special.p))
            if any(kind == special.kind and abs(where[0] - a) <= 1e-6 * span[0]
                   and abs(where[1] - b) <= 1e-6 * span[1] for kind, a, b in seen):
                continue  # the same point, found on a fold curve and on a Hopf curve
            seen.append((special.kind, *where))
            marker, label = _CODIM2_MARKERS[special.kind]
            ax.plot(*where, marker=marker, color="black", ms=7, ls="none", zorder=5)
            labeller.place(f"{label} ({name} = {where[0]:.6g}, {second} = {where[1]:.6g})",
                           where)
    for kind in dict.fromkeys(kind for kind, *_ in seen):
        marker, label = _CODIM2_MARKERS[kind]
        handles.append(_proxy(color="black", marker=marker, ms=7, ls="none",
                              label="cusp" if kind == "cusp" else "Bogdanov-Takens"))
    _legend(fig, ax, handles, own_figure)
    return fig


BAND = "#1f77b4"


END_LABELS = {"cusp": "cusp", "bogdanov-takens": "BT"}
"""The special points a swept curve ends in, and their labels."""


def plot_fold_band(curve: Branch, *, first: str = "p1", reference: Branch | None = None,
                   sigmas: float = 2.0, ax: Axes | None = None, kind: str = "fold") -> Figure:
    """A swept fold curve (:mod:`coarseframe.sweep`; ``kind`` hopf: a swept Hopf curve) with
    its confidence band: the second parameter across, the first (the last coordinate of the
    points' x) up; each point with its error bar, a band of ``sigmas`` standard errors along
    each fold's run (the two halves of the curve either side of its cusp), the cusp (or the
    Bogdanov-Takens point) with its error bars in both parameters; ``reference`` (an exact
    curve, say the mean field's) as a thin grey line."""
    from matplotlib.patches import Patch

    if not curve.points:
        raise InputError(f"no {kind} points to plot")
    own_figure = ax is None
    fig, ax = _figure_with(ax, 7.5, 5.6)
    cusp = next((s for s in curve.special_points if s.kind in END_LABELS), None)
    split = cusp.after + 1 if cusp is not None else len(curve.points)
    handles = []
    if reference is not None and reference.points:
        ax.plot([pt.p for pt in reference.points], [pt.x[-1] for pt in reference.points],
                color=REFERENCE, lw=1.0, zorder=1)
        handles.append(_proxy(color=REFERENCE, lw=1.0, label=f"reference (exact) {kind} curve"))
    for run in (curve.points[:split], curve.points[split:]):
        if not run:
            continue
        order = np.argsort([pt.p for pt in run])
        p2 = np.array([run[k].p for k in order])
        p1 = np.array([run[k].x[-1] for k in order])
        err = np.array([run[k].x_stderr[-1] if len(run[k].x_stderr) else 0.0 for k in order])
        ax.fill_between(p2, p1 - sigmas * err, p1 + sigmas * err, color=BAND, alpha=0.25,
                        lw=0, zorder=2)
        ax.errorbar(p2, p1, yerr=err, color=BAND, marker="o", ms=3.5, lw=1.0, capsize=2,
                    zorder=3)
    handles.append(_proxy(color=BAND, marker="o", ms=3.5, lw=1.0, label=f"{kind} points ± s.e."))
    handles.append(Patch(color=BAND, alpha=0.25, label=f"± {sigmas:g} s.e. band"))
    name, second = display_name(first), display_name(curve.parameter)
    if cusp is not None:
        p1_err = float(cusp.x_stderr[-1]) if len(cusp.x_stderr) else 0.0
        ax.errorbar([cusp.p], [cusp.x[-1]], xerr=[cusp.p_stderr], yerr=[p1_err],
                    color="black", marker="^", ms=7, capsize=3, ls="none", zorder=5)
        handles.append(_proxy(color="black", marker="^", ms=7, ls="none",
                              label=f"{END_LABELS[cusp.kind]}: {second} = {cusp.p:.5g} ± "
                                    f"{cusp.p_stderr:.2g}, "
                                    f"{name} = {cusp.x[-1]:.5g} ± {p1_err:.2g}"))
    _style(ax, second, name)
    ax.set_title(f"{curve.model}: {kind} curve swept in {second}", fontsize=TITLE_SIZE)
    _legend(fig, ax, handles, own_figure)
    return fig
