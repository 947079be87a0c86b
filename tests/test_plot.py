"""Figures: each writes a PNG, and the drawn artists say what the figure claims (line styles
by stability, folds, zoom, labels clear of each other), on branches built from the ODE's
analytic answers."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from coarseframe_no_oxidation_ode.model import NoOxidationKinetics

from coarseframe.results import LoopIteration
from coarseframe.errors import InputError
from coarseframe.plot import (
    display_name,
    estimate_text,
    plot_branch,
    plot_eigenvalues,
    plot_transients,
    save,
)
from coarseframe.results import Branch, BranchPoint, SpecialPoint

KINETICS = NoOxidationKinetics()
T = KINETICS.T
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def analytic_branch(theta, *, noise: float = 0.0, extra: bool = False) -> Branch:
    """Branch points on kr(theta) with the exact stability; ``extra`` prepends a second coarse
    variable (m = 2) so the coverage sits at index 1."""
    theta = np.asarray(theta, dtype=np.float64)
    kr = KINETICS.steady_kr(theta)
    points = []
    for t, p in zip(theta, kr, strict=True):
        rate = float(KINETICS.rate_dtheta(t, p))
        x = [1 - t, t] if extra else [t]
        points.append(BranchPoint(x=x, x_stderr=[noise] * len(x), p=p, p_stderr=10 * noise,
                                  eigenvalues=[np.exp(rate * T)], stable=rate < 0,
                                  coarse_steps=1))
    folds = []
    for ft, fk in KINETICS.folds():
        if theta.min() < ft < theta.max():
            after = int(np.searchsorted(theta, ft)) - 1
            folds.append(SpecialPoint(kind="fold", x=[1 - ft, ft] if extra else [ft], p=fk,
                              p_stderr=50 * noise, after=after))
    return Branch(model="no-oxidation-ode", parameter="kr", points=points, special_points=folds)


def s_curve_theta() -> np.ndarray:
    """Coverages of an S-shaped trace for kr in about [2, 30], denser on the upper hairpin."""
    return np.concatenate([np.linspace(0.035, 0.97, 24), np.linspace(0.972, 0.9899, 10)])


@pytest.fixture(scope="module")
def s_branch() -> Branch:
    return analytic_branch(s_curve_theta())


@pytest.fixture(scope="module")
def noisy_branch() -> Branch:
    return analytic_branch(s_curve_theta(), noise=1e-3)


def lines_by_gid(ax, gid):
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def assert_png(path):
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 5_000


def test_branch_png_runs_and_folds(s_branch, tmp_path):
    fig = plot_branch(s_branch, coarse_names=("theta",))
    ax = fig.axes[0]
    stable, unstable = lines_by_gid(ax, "stable"), lines_by_gid(ax, "unstable")
    # S-curve: stable lower, unstable middle, stable upper
    assert (len(stable), len(unstable)) == (2, 1)
    assert {line.get_linestyle() for line in stable} == {"-"}
    assert unstable[0].get_linestyle() == "--"
    # the runs meet at the folds: no gap, and the split vertex is the fold itself
    folds = [(f.p, f.x[0]) for f in s_branch.folds]
    ordered = sorted(stable + unstable, key=lambda line: line.get_xydata()[0, 1])
    for left, right, fold in zip(ordered[:-1], ordered[1:], folds, strict=True):
        np.testing.assert_array_equal(left.get_xydata()[-1], right.get_xydata()[0])
        np.testing.assert_allclose(left.get_xydata()[-1], fold)
    marks = lines_by_gid(ax, "fold")
    assert len(marks) == 1 and marks[0].get_marker() == "D"
    np.testing.assert_allclose(marks[0].get_xydata(), folds)
    labels = sorted(text.get_text() for text in ax.texts)
    assert labels == ["fold kr = 26.0204", "fold kr = 3.95959"]
    assert ax.get_ylabel() == "θ" and ax.get_title() == "no-oxidation-ode"
    path = save(fig, tmp_path / "deep" / "dir" / "branch.png")
    assert_png(path)


def test_fold_labels_stay_inside_and_apart(noisy_branch):
    fig = plot_branch(noisy_branch, coarse_names=("theta",), zoom=None)
    ax = fig.axes[0]
    fig.draw_without_rendering()
    boxes = [text.get_window_extent() for text in ax.texts]
    frame = ax.get_window_extent()
    assert len(boxes) == 2 and not boxes[0].overlaps(boxes[1])
    for box in boxes:
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1
        assert frame.y0 <= box.y0 and box.y1 <= frame.y1
    assert sorted(text.get_text() for text in ax.texts) == [
        "fold kr = 26.02 ± 0.05", "fold kr = 3.96 ± 0.05"]
    assert len(lines_by_gid(ax, "fold")) == 1


def test_error_bars_only_with_errors(s_branch, noisy_branch):
    assert not plot_branch(s_branch, zoom=None).axes[0].collections
    assert plot_branch(noisy_branch, zoom=None).axes[0].collections


def test_hairpin_zoom(s_branch):
    fig = plot_branch(s_branch, coarse_names=("theta",))
    assert len(fig.axes) == 2
    lo, hi = fig.axes[1].get_ylim()
    fold_theta = max(f.x[0] for f in s_branch.folds)
    top = s_branch.x.max()
    assert lo < fold_theta < top < hi and hi - lo < 0.1
    assert any(text.get_text().startswith("fold kr = 26.02") for text in fig.axes[1].texts)
    assert [p.get_gid() for p in fig.axes[0].patches] == ["zoom window"]
    assert len(plot_branch(s_branch, zoom=None).axes) == 1
    explicit = plot_branch(s_branch, zoom=(0.4, 0.6))
    assert explicit.axes[1].get_ylim() == (0.4, 0.6)


def test_zoom_and_given_axes(s_branch):
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    fig = plot_branch(s_branch, ax=ax)  # "auto" zoom is off with a given axes
    assert fig is ax.figure and len(fig.axes) == 1
    assert ax.get_legend() is not None
    with pytest.raises(InputError, match="zoom"):
        plot_branch(s_branch, zoom=(0.9, 1.0), ax=Figure().subplots())
    with pytest.raises(InputError, match="zoom"):
        plot_branch(s_branch, zoom=(1.0, 0.9))


def test_single_stability_class():
    branch = analytic_branch(np.linspace(0.03, 0.3, 8))  # lower branch only, kr from 32 to 5
    fig = plot_branch(branch)
    ax = fig.axes[0]
    assert len(fig.axes) == 1 and not ax.texts
    assert len(lines_by_gid(ax, "stable")) == 1 and not lines_by_gid(ax, "unstable")
    assert not lines_by_gid(ax, "fold")
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["stable"]
    fig = plot_eigenvalues(branch)
    assert not lines_by_gid(fig.axes[0], "fold")
    assert [t.get_text() for t in fig.legends[0].get_texts()][0] == "|μ| max, stable"


def test_two_coarse_variables():
    branch = analytic_branch(s_curve_theta(), extra=True)
    fig = plot_branch(branch, observable=1)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "x[1]"
    drawn = np.vstack([line.get_xydata() for line in lines_by_gid(ax, "stable points")
                       + lines_by_gid(ax, "unstable points")])
    np.testing.assert_allclose(np.sort(drawn[:, 1]), np.sort(branch.x[:, 1]))
    np.testing.assert_allclose(lines_by_gid(ax, "fold")[0].get_xydata()[:, 1],
                               [f.x[1] for f in branch.folds])
    with pytest.raises(InputError, match="observable 2"):
        plot_branch(branch, observable=2)
    fig = plot_branch(branch, observable="max")
    drawn = np.vstack([line.get_xydata() for line in lines_by_gid(fig.axes[0], "stable points")
                       + lines_by_gid(fig.axes[0], "unstable points")])
    np.testing.assert_allclose(np.sort(drawn[:, 1]), np.sort(branch.x.max(axis=1)))
    assert fig.axes[0].get_ylabel() == "max"
    assert len(plot_eigenvalues(branch).axes) == 1


def test_reference_curves(s_branch):
    theta = np.linspace(0.01, 0.99, 200)
    pair = plot_branch(s_branch, reference=(KINETICS.steady_kr(theta), theta), zoom=None)
    assert len(lines_by_gid(pair.axes[0], "reference")) == 1
    assert "mean field (ODE)" in [t.get_text() for t in pair.legends[0].get_texts()]
    other = plot_branch(s_branch, reference=s_branch, reference_label="ODE trace", zoom=None)
    np.testing.assert_allclose(lines_by_gid(other.axes[0], "reference")[0].get_xydata(),
                               np.column_stack([s_branch.p, s_branch.x[:, 0]]))
    assert "ODE trace" in [t.get_text() for t in other.legends[0].get_texts()]
    with pytest.raises(InputError, match="reference"):
        plot_branch(s_branch, reference=(np.ones(3), np.ones(4)))


def test_eigenvalues(s_branch, tmp_path):
    fig = plot_eigenvalues(s_branch, horizon=T)
    top, rates = fig.axes
    mu = np.array([abs(pt.multipliers[0]) for pt in s_branch.points])
    drawn = np.vstack([line.get_xydata() for line in lines_by_gid(top, "stable points")
                       + lines_by_gid(top, "unstable points")])
    np.testing.assert_allclose(np.sort(drawn[:, 1]), np.sort(mu))
    unstable = lines_by_gid(top, "unstable points")[0].get_xydata()[:, 1]
    assert np.all(unstable > 1)
    rate = np.vstack([line.get_xydata() for line in lines_by_gid(rates, "stable points")
                      + lines_by_gid(rates, "unstable points")])[:, 1]
    np.testing.assert_allclose(np.sort(rate), np.sort(np.log(mu) / T))
    # fold lines lie between the points they separate
    u = lines_by_gid(top, "real part")[0].get_xdata()
    where = [line.get_xdata()[0] for line in lines_by_gid(top, "fold")]
    assert len(where) == 2
    for fold, position in zip(s_branch.folds, sorted(where), strict=True):
        assert u[fold.after] < position < u[fold.after + 1]
    assert_png(save(fig, tmp_path / "eig.png"))
    by_index = plot_eigenvalues(s_branch, along="index")
    u = lines_by_gid(by_index.axes[0], "real part")[0].get_xdata()
    np.testing.assert_array_equal(u, np.arange(len(s_branch.points)))
    with pytest.raises(InputError, match="horizon"):
        plot_eigenvalues(s_branch, horizon=-1.0)
    with pytest.raises(InputError, match="along"):
        plot_eigenvalues(s_branch, along="time")  # type: ignore[arg-type]


def closed_loop(iterations: int = 30) -> list[LoopIteration]:
    """The paper's Fig. 3 loop on the ODE: u = -K z from the two given points."""
    x0, p0, x1, p1, step = 0.4657, 3.985, 0.4920, 3.9617, 0.025
    a, beta = (x1 - x0) / step, (p1 - p0) / step
    gains = np.array([0.06617, -0.21963])
    x, q, history = x1, 0.0, []
    for k in range(iterations):
        p = p1 - gains @ np.array([x - x1, q])
        mean = x + T * float(KINETICS.rate(x, p))  # an Euler step is enough for a figure
        g = a * (x - x1) + beta * (p - p1) - step
        history.append(LoopIteration(k=k, x=[x], p=p, q=q, g=g, mean=[mean], stderr=[1e-4]))
        x, q = mean, q + g
    return history


def test_transients(tmp_path):
    history = closed_loop()
    fig = plot_transients(history, parameter="kr", coarse_names=("theta",),
                          target=(0.5157, 3.9617))
    panels = {ax.get_title(): ax for ax in fig.axes}
    ax_x, ax_p, ax_phase = (panels[title] for title in (
        "(a) coarse state θ", "(b) control action kr", "(c) phase portrait θ–kr"))
    np.testing.assert_allclose(lines_by_gid(ax_x, "x")[0].get_ydata(),
                               [it.x[0] for it in history])
    np.testing.assert_allclose(lines_by_gid(ax_p, "p")[0].get_ydata(),
                               [it.p for it in history])
    np.testing.assert_allclose(lines_by_gid(ax_phase, "start")[0].get_xydata(),
                               [[history[0].p, history[0].x[0]]])
    np.testing.assert_allclose(lines_by_gid(ax_phase, "end")[0].get_xydata(),
                               [[history[-1].p, history[-1].x[0]]])
    assert lines_by_gid(ax_phase, "target")[0].get_marker() == "x"
    assert_png(save(fig, tmp_path / "loop.png"))
    with pytest.raises(InputError, match="history"):
        plot_transients([])


def test_save_rejects_other_formats(s_branch, tmp_path):
    fig = plot_branch(s_branch, zoom=None)
    with pytest.raises(InputError, match="png"):
        save(fig, tmp_path / "branch.pdf")
    assert not list(tmp_path.iterdir())


def test_save_closes_pyplot_figures(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, ax = plt.subplots()
    fig = plot_branch(analytic_branch(np.linspace(0.03, 0.3, 5)), ax=ax)
    assert plt.fignum_exists(fig.number)
    assert_png(save(fig, tmp_path / "managed.PNG"))
    assert not plt.fignum_exists(fig.number)


def test_text_helpers():
    assert estimate_text(26.020412, 0.05) == "26.02 ± 0.05"
    assert estimate_text(3.959587, 0.013) == "3.960 ± 0.013"
    assert estimate_text(3.959587, 0.0) == "3.95959"
    assert estimate_text(3.959587, float("nan")) == "3.95959"
    assert estimate_text(26.020412503619724, 6.68e-13) == "26.0204 ± 7e-13"
    assert estimate_text(1234.4, 23.0) == "1234 ± 23"
    assert display_name("theta") == "θ" and display_name("kr") == "kr"


def test_import_does_not_load_matplotlib():
    code = "import sys, coarseframe.plot; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
