"""The CO-oxidation KMC against exact answers: the master equation on a tiny lattice, its
mean increment against the mean field's, the lattice rounding of the lift, and the reference
check every installed stochastic model passes."""

from __future__ import annotations

import itertools
from importlib.metadata import entry_points

import numpy as np
import pytest
from coarseframe_co_oxidation_kmc import CoOxidationKMC
from coarseframe_co_oxidation_kmc.model import lattice_counts
from coarseframe_co_oxidation_ode import CoOxidationODE
from scipy.linalg import expm

from coarseframe import CoarseTimestepper, Registry
from coarseframe.testing import assert_timestepper_conforms


def test_found_through_its_entry_point_with_the_ode_as_reference():
    registry = Registry()
    entry = registry.get("timestepper", "co-oxidation-kmc")
    assert entry.distribution == "coarseframe-co-oxidation-kmc"
    assert {ep.name: ep.value for ep in entry_points(group="coarseframe")}[
        "co-oxidation-kmc"] == "coarseframe_co_oxidation_kmc.plugin"
    model = registry.create("timestepper", "co-oxidation-kmc", sites=1000, realizations=2)
    assert model.reference_model == "co-oxidation-ode"
    assert_timestepper_conforms(model, [0.1, 0.2, 0.5], 1.0)


@pytest.mark.parametrize("x", [[0.1, 0.2, 0.5], [1 / 3, 1 / 3, 1 / 3], [0.0, 0.9999, 0.0001]])
def test_lift_rounds_onto_the_lattice(x):
    counts = lattice_counts(np.array(x), 7)
    assert counts.sum() <= 7 and np.all(counts >= 0)
    assert np.abs(counts - np.array(x) * 7).max() <= 1.0
    with pytest.raises(ValueError, match="exceed 1"):
        lattice_counts(np.array([0.6, 0.3, 0.2]), 7)


def master_equation_mean(model: CoOxidationKMC, start: tuple[int, int, int], q2: float,
                         horizon: float) -> np.ndarray:
    """E[(n_O, n_CO, n_B)(horizon)] / N from the generator of the master equation on every
    lattice state, built from the propensities of the module docstring."""
    n = model.sites
    states = [s for s in itertools.product(range(n + 1), repeat=3) if sum(s) <= n]
    index = {s: i for i, s in enumerate(states)}
    generator = np.zeros((len(states), len(states)))
    pair = 1.0 / (n * (n - 1))
    for (o, co, b), i in index.items():
        v = n - o - co - b
        moves = [((2, 0, 0), model.q1 * n * v * (v - 1) * pair),
                 ((-2, 0, 0), model.q5 * n * o * (o - 1) * pair),
                 ((0, 1, 0), q2 * v), ((0, -1, 0), model.q6 * co),
                 ((-1, -1, 0), model.q3 * n * o * co * pair),
                 ((0, 0, 1), model.q4 * v), ((0, 0, -1), model.k * model.q4 * b)]
        for (do, dco, db), rate in moves:
            if rate > 0:
                generator[index[(o + do, co + dco, b + db)], i] += rate
                generator[i, i] -= rate
    initial = np.zeros(len(states))
    initial[index[start]] = 1.0
    final = expm(generator * horizon) @ initial
    return final @ np.array(states) / n


def test_kmc_is_exact_against_the_master_equation():
    """A 6-site lattice (84 states), 5000 realizations: the coarse mean within 4.5
    standard errors of the master equation's, per coverage."""
    model = CoOxidationKMC(sites=6, realizations=5000, T=0.5)
    start, q2 = (2, 1, 1), 1.5
    exact = master_equation_mean(model, start, q2, model.T)
    step = CoarseTimestepper(model, seed=5, executor="serial")(np.array(start) / 6, q2)
    assert np.all(np.abs(step.mean - exact) <= 4.5 * step.stderr), (step.mean, exact)


@pytest.mark.parametrize("x, q2", [([0.1, 0.2, 0.5], 1.0), ([0.05, 0.3, 0.46], 1.052),
                                   ([0.3, 0.05, 0.2], 0.5), ([0.02, 0.5, 0.33], 1.0516)])
def test_mean_increment_is_the_mean_fields(x, q2):
    """Over a short horizon tau the mean increment of the coverages is the mean field's,
    x(tau) - x = int_0^tau f (the right-hand side integrated along the step), within 4.5
    standard errors: 20000 sites, 2000 realizations, tau = 0.05 (increments of ~1e-2
    measured to ~3e-5; the lattice's finite-size bias, O(increment / N z), is ~1e-6)."""
    tau = 0.05
    kmc = CoOxidationKMC(sites=20000, realizations=2000, T=tau)
    ode = CoOxidationODE(T=tau)
    step = CoarseTimestepper(kmc, seed=11, executor="serial")(x, q2)
    increment = ode.time_T_map(x, q2) - np.array(x)
    assert np.all(np.abs(step.mean - np.array(x) - increment) <= 4.5 * step.stderr), (
        step.mean - np.array(x), increment, step.stderr)


@pytest.mark.parametrize("coarseframe_reference_model", ["co-oxidation-kmc"])
def test_reference_agreement(coarseframe_reference_check):
    """At the model's own reference_states, with coarseframe_reference_params' system size."""
    assert len(coarseframe_reference_check()) == 3
