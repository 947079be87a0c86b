"""The reaction-network timesteppers: the compiled SSA against an independent direct method on
GillesPy2's own propensity strings (KS tests), the rate equations against hand-written ones and
a scipy root solve, the toggle switch's mean field traced through both folds against an
extended-system solve, and the errors a user meets."""

import math
import subprocess
import sys
from pathlib import Path

import gillespy2
import numba
import numpy as np
import pytest
from coarseframe_reaction_network import ReactionNetworkODE, ReactionNetworkSSA
from coarseframe_reaction_network import rng as kernel_rng
from coarseframe_reaction_network.toggle import toggle_switch
from scipy.optimize import fsolve
from scipy.stats import ks_2samp

import coarseframe_reaction_network
from coarseframe import CoarseTimestepper, Registry
from coarseframe.errors import InputError
from coarseframe.testing import assert_timestepper_conforms

SBML = str(Path(coarseframe_reaction_network.__file__).with_name("toggle_switch.xml"))


def dimerization() -> gillespy2.Model:
    """Mass action of every order GillesPy2 has: 0 -> A, 2A -> B, A + B -> C, C -> 0."""
    model = gillespy2.Model(name="dimerization", volume=20.0)
    model.add_parameter([gillespy2.Parameter(name=n, expression=v)
                         for n, v in (("k0", 8.0), ("k1", 0.5), ("k2", 0.3), ("k3", 1.0))])
    a, b, c = (gillespy2.Species(name=n, initial_value=v) for n, v in (("A", 30), ("B", 10),
                                                                          ("C", 5)))
    model.add_species([a, b, c])
    model.add_reaction([
        gillespy2.Reaction(name="inflow", products={a: 1}, rate="k0"),
        gillespy2.Reaction(name="dimer", reactants={a: 2}, products={b: 1}, rate="k1"),
        gillespy2.Reaction(name="bind", reactants={a: 1, b: 1}, products={c: 1}, rate="k2"),
        gillespy2.Reaction(name="decay", reactants={c: 1}, rate="k3")])
    return model


def direct_method(model: gillespy2.Model, counts: dict, horizon: float,
                  rng: np.random.Generator) -> dict:
    """Textbook Gillespie direct method, evaluating GillesPy2's propensity strings in Python."""
    values = {name: float(p.value) for name, p in model.listOfParameters.items()}
    names = list(model.listOfReactions)
    laws = [compile(model.listOfReactions[r].propensity_function, r, "eval") for r in names]
    n, t = dict(counts), 0.0
    while True:
        scope = {**values, **n, "vol": model.volume, "pow": math.pow}
        a = np.array([eval(law, scope) for law in laws])
        total = a.sum()
        if total <= 0:
            return n
        t += rng.exponential(1 / total)
        if t > horizon:
            return n
        reaction = model.listOfReactions[names[rng.choice(len(a), p=a / total)]]
        for s, o in reaction.reactants.items():
            n[getattr(s, "name", s)] -= o
        for s, o in reaction.products.items():
            n[getattr(s, "name", s)] += o


def builder(name: str) -> str:
    return f"{__name__}:{name}"


@pytest.mark.parametrize("model, x, p", [(ReactionNetworkSSA(realizations=2), [1.0, 2.0], 4.5),
                                         (ReactionNetworkODE(), [1.0, 2.0], 4.5)])
def test_conforms(model, x, p):
    assert_timestepper_conforms(model, x, p)


@pytest.mark.parametrize("source, x, p, horizon", [
    ("toggle", [1.0, 2.5], 4.5, 0.5), ("toggle", [4.0, 0.2], 3.0, 1.0),
    ("dimerization", [1.5, 0.5, 0.25], 0.5, 0.3)])
def test_kernel_agrees_in_distribution_with_a_direct_method(source, x, p, horizon):
    """Counts after one horizon from the same lifted state: KS on every species (a discrete
    distribution makes KS conservative), 400 samples each, fixed seeds; the toggle at volume
    10 (tens of molecules) to keep the Python direct method fast."""
    factory = toggle_switch if source == "toggle" else dimerization
    gmodel = factory()
    gmodel.volume = 10.0 if source == "toggle" else gmodel.volume
    species = "U,V" if source == "toggle" else "A,B,C"
    model = ReactionNetworkSSA(model=builder(factory.__name__), species=species, T=horizon,
                               volume=gmodel.volume)
    gmodel.listOfParameters[model.parameter].expression = str(p)
    gmodel._resolve_all_parameters()
    rng = np.random.default_rng(11)
    lifted = model.lift(np.array(x), p, rng)
    ours = np.array([model.evolve(lifted, p, horizon, rng) for _ in range(400)])
    start = dict(zip(model.network.species, (int(c) for c in lifted), strict=True))
    theirs = [direct_method(gmodel, start, horizon, rng) for _ in range(400)]
    for i, name in enumerate(model.network.species):
        other = [sample[name] for sample in theirs]
        assert ks_2samp(ours[:, i], other).pvalue > 1e-3, name
        spread = math.sqrt((ours[:, i].var() + np.var(other)) / 400)
        assert abs(ours[:, i].mean() - np.mean(other)) <= 4.5 * spread, name


def toggle_rate(u, v, a1, a2=4.0, b=2.0, g=2.0):
    return np.array([a1 / (1 + v ** b) - u, a2 / (1 + u ** g) - v])


def test_rate_equations_are_the_toggle_switch():
    model = ReactionNetworkODE()
    for u, v, a1 in [(0.3, 2.0, 4.5), (3.0, 0.1, 2.0), (1.0, 1.0, 6.0)]:
        np.testing.assert_allclose(model.rate(np.array([u, v]), a1), toggle_rate(u, v, a1),
                                   rtol=1e-14)


def test_mass_action_mean_field_is_the_macroscopic_limit():
    """dA/dt = k0 - 2 k1 a^2 - k2 a b, dB/dt = k1 a^2 - k2 a b, dC/dt = k2 a b - k3 c."""
    model = ReactionNetworkODE(model=builder("dimerization"))
    a, b, c = 1.2, 0.7, 0.3
    expected = [8.0 - 2 * 0.5 * a * a - 0.3 * a * b, 0.5 * a * a - 0.3 * a * b,
                0.3 * a * b - c]
    np.testing.assert_allclose(model.rate(np.array([a, b, c]), 8.0), expected, rtol=1e-14)


def test_steady_states_match_a_root_solve():
    """The three steady states at a1 = 4.5 (scipy's fsolve on the hand-written equations) are
    fixed points of Phi_T to the integrator's tolerance."""
    model = ReactionNetworkODE()
    roots = {tuple(np.round(fsolve(lambda z: toggle_rate(*z, 4.5), guess, xtol=1e-13), 9))
             for guess in [(4.0, 0.1), (0.2, 3.5), (1.2, 1.5)]}
    assert len(roots) == 3
    with CoarseTimestepper(model) as phi:
        for root in roots:
            assert np.abs(phi(np.array(root), 4.5).mean - root).max() < 1e-8


def extended_system_folds():
    """Folds of the toggle switch in a1: F = 0 and det dF/dx = 0, solved by scipy."""
    def system(z):
        u, v, a1 = z
        jacobian = [[-1, -a1 * 2 * v / (1 + v * v) ** 2], [-4.0 * 2 * u / (1 + u * u) ** 2, -1]]
        return [*toggle_rate(u, v, a1), np.linalg.det(jacobian)]

    return sorted(fsolve(system, guess, xtol=1e-12)[2] for guess in [(2.5, 0.6, 3.5),
                                                                       (0.6, 2.9, 5.8)])


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_mean_field_is_traced_through_both_folds(continuator):
    registry = Registry()
    model = registry.create("timestepper", "reaction-network-ode")
    branch = registry.create("continuator", continuator, p_range=(2.0, 8.0)).trace(
        CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    assert sorted(f.p for f in branch.folds) == pytest.approx(extended_system_folds(), rel=1e-7)


def test_sbml_file_gives_the_same_network():
    python, sbml = ReactionNetworkODE(), ReactionNetworkODE(model=SBML)
    assert sbml.network.species == python.network.species and sbml.volume == 40.0
    x = np.array([0.7, 2.2])
    np.testing.assert_allclose(sbml.rate(x, 4.0), python.rate(x, 4.0), rtol=1e-14)


def test_options_resolve_and_are_shared_with_the_reference():
    model = Registry().create("timestepper", "reaction-network", species="V", volume=100)
    assert (model.coarse_names, model.parameter, model.volume) == (("V",), "a1", 100.0)
    from coarseframe.testing import reference_for

    reference = reference_for(Registry(), model)
    assert (reference.coarse_names, reference.parameter, reference.volume) == (("V",), "a1",
                                                                              100.0)


def test_errors_name_what_was_given_and_list_what_the_model_has():
    with pytest.raises(InputError, match=r"species 'W' is not in model 'toggle_switch'; "
                                         r"it has: U, V"):
        ReactionNetworkSSA(species="U,W")
    with pytest.raises(InputError, match=r"parameter 'k' is not in model 'toggle_switch'; "
                                         r"it has: a1, a2, b, g, mu"):
        ReactionNetworkODE(parameter="k")
    with pytest.raises(InputError, match="no such SBML file"):
        ReactionNetworkODE(model="missing.xml")
    with pytest.raises(InputError, match="volume = -1"):
        ReactionNetworkODE(volume=-1)


def uncompilable() -> gillespy2.Model:
    model = gillespy2.Model(name="odd")
    model.add_parameter(gillespy2.Parameter(name="k", expression=1.0))
    x = gillespy2.Species(name="X", initial_value=1)
    model.add_species(x)
    model.add_reaction(gillespy2.Reaction(name="wobble", reactants={x: 1},
                                          propensity_function="k * sin(X)"))
    return model


def test_a_rate_law_it_cannot_compile_names_the_reaction():
    with pytest.raises(InputError, match=r"reaction 'wobble': cannot compile its rate law "
                                         r"\('sin\(X\)'"):
        ReactionNetworkSSA(model=builder("uncompilable"))


def annihilation() -> gillespy2.Model:
    """0 -> A (k0), 2A -> 0 (k1): propensities k0 vol and k1 n (n - 1) / vol."""
    model = gillespy2.Model(name="annihilation", volume=4.0)
    model.add_parameter([gillespy2.Parameter(name="k0", expression=3.0),
                         gillespy2.Parameter(name="k1", expression=0.8)])
    a = gillespy2.Species(name="A", initial_value=0)
    model.add_species(a)
    model.add_reaction([gillespy2.Reaction(name="make", products={a: 1}, rate="k0"),
                        gillespy2.Reaction(name="annihilate", reactants={a: 2}, rate="k1")])
    return model


def test_kernel_matches_the_master_equation():
    """The counts after T = 0.7 from n = 12 against the master equation's solution
    (truncated at 80 molecules, probability mass beyond ~1e-30), chi-square on 4000 samples
    of a coarse step (one numba call, each realization seeded by the compiled SeedSequence;
    the KS tests above go through evolve)."""
    from scipy.linalg import expm
    from scipy.stats import chisquare

    model = ReactionNetworkSSA(model=builder("annihilation"), T=0.7, x_max=20)
    top, volume, k0, k1 = 80, 4.0, 3.0, 0.8
    generator = np.zeros((top + 1, top + 1))
    for n in range(top + 1):
        if n < top:
            generator[n, n + 1] = k0 * volume
        if n >= 2:
            generator[n, n - 2] = k1 * n * (n - 1) / volume
        generator[n, n] = -generator[n].sum()
    exact = expm(generator * 0.7)[12]
    with CoarseTimestepper(model, realizations=4000, seed=5, executor="serial") as phi:
        samples = phi(np.array([3.0]), k0).samples[:, 0] * volume  # the block path
    counts = np.bincount(np.round(samples).astype(int), minlength=top + 1)[:top + 1]
    expected = 4000 * exact
    keep = expected >= 5
    observed = np.append(counts[keep], counts[~keep].sum())
    expected = np.append(expected[keep], expected[~keep].sum())
    assert chisquare(observed, expected * observed.sum() / expected.sum()).pvalue > 1e-3


def test_compiled_seeding_is_numpys_seed_sequence():
    """seed_state gives realization i exactly SeedSequence(entropy, spawn_key=(*key, i))'s
    generate_state(4, uint64), for coarseframe's 128-bit entropies, keys and wide indices."""
    draw = np.random.default_rng(17)
    state = np.empty(4, dtype=np.uint64)
    for trial in range(200):
        entropy = int(draw.integers(2**63)) << int(draw.integers(0, 66)) | trial % 3
        key = tuple(int(k) for k in draw.integers(0, 2**40, size=int(draw.integers(0, 4))))
        index = int(draw.integers(2**40) if trial % 2 else draw.integers(500))
        kernel_rng.seed_state(kernel_rng.entropy_prefix(entropy, key), index, state)
        expected = np.random.SeedSequence(entropy, spawn_key=(*key, index)).generate_state(
            4, np.uint64)
        assert np.array_equal(state, expected), (entropy, key, index)


@numba.njit
def _xoshiro_words(state, count):
    out = np.empty(count, dtype=np.uint64)
    for i in range(count):
        out[i] = kernel_rng.next_uint64(state)
    return out


def test_xoshiro256pp_matches_the_reference_implementation():
    """The first ten words from the state (0, 0, 0, 1), as Vigna's xoshiro256plusplus.c
    gives them."""
    expected = [0x800000, 0x800011, 0x2200000800011, 0x2200044000020, 0x22000448008A1,
                0x1102100802208A0, 0x114002284200880, 0x402896644A64095, 0x8A14A0A244ACC891,
                0x8C88BA4680B20495]
    words = _xoshiro_words(np.array([0, 0, 0, 1], dtype=np.uint64), 10)
    assert [int(w) for w in words] == expected


@numba.njit
def _from_array(source):
    words, position = source
    position[0] += 1
    return words[position[0] - 1]


@numba.njit
def _exponentials(words, count):
    position = np.zeros(1, dtype=np.int64)
    out = np.empty(count)
    for i in range(count):
        out[i] = kernel_rng._exponential(_from_array, (words, position))
    return out, position[0]


def test_exponential_is_numpys_ziggurat():
    """On the same 64-bit words (PCG64's), the ziggurat draws what numpy's
    standard_exponential draws, to the last bits of its tables, taking the same words (one
    misplaced rejection would shift every later draw): 200,000 draws, about 2% rejected."""
    count = 200_000
    words = np.random.PCG64(5).random_raw(int(count * 1.1))
    ours, used = _exponentials(words, count)
    assert used <= words.size
    expected = np.random.Generator(np.random.PCG64(5)).standard_exponential(count)
    np.testing.assert_allclose(ours, expected, rtol=1e-12, atol=0)


def test_blocks_are_the_same_however_an_executor_splits_them():
    model = ReactionNetworkSSA(realizations=30)
    steps = []
    for executor, workers in (("serial", 1), ("threads", 2), ("threads", 7)):
        with CoarseTimestepper(model, seed=4, executor=executor, workers=workers) as phi:
            steps.append(phi(np.array([1.0, 2.5]), 4.5))
    assert steps[0] == steps[1] == steps[2]


def decay() -> gillespy2.Model:
    """A -> 0 at rate k: a network of one reaction."""
    model = gillespy2.Model(name="decay", volume=10.0)
    model.add_parameter(gillespy2.Parameter(name="k", expression=0.8))
    a = gillespy2.Species(name="A", initial_value=50)
    model.add_species(a)
    model.add_reaction(gillespy2.Reaction(name="decay", reactants={a: 1}, rate="k"))
    return model


def test_a_single_reaction_network_gives_the_binomial_survivors():
    """From 50 molecules each survives T = 0.9 with probability exp(-k T): chi-square of 3000
    samples against the binomial law."""
    from scipy.stats import binom, chisquare

    model = ReactionNetworkSSA(model=builder("decay"), T=0.9)
    with CoarseTimestepper(model, realizations=3000, seed=8, executor="serial") as phi:
        counts = np.round(phi(np.array([5.0]), 0.8).samples[:, 0] * 10.0).astype(int)
    expected = 3000 * binom.pmf(np.arange(51), 50, math.exp(-0.8 * 0.9))
    observed = np.bincount(counts, minlength=51)
    keep = expected >= 5
    observed = np.append(observed[keep], observed[~keep].sum())
    expected = np.append(expected[keep], expected[~keep].sum())
    assert chisquare(observed, expected * observed.sum() / expected.sum()).pvalue > 1e-3


def test_the_plugin_imports_gillespy2_without_a_root_log_handler():
    """GillesPy2's numpy solvers add a handler to the root logger at import, which printed
    every warning of a trace twice; the plugin's import undoes it (a fresh interpreter, since
    this one has imported gillespy2 already)."""
    code = ("import logging; from coarseframe_reaction_network.toggle import toggle_switch; "
            "toggle_switch(); import gillespy2; print(len(logging.getLogger().handlers))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "0"


def test_linearization_near_the_upper_fold_is_the_mean_fields():
    """At volume 40 one realization's spread is 11% of the state, so the noise rule's step
    (4 spreads) would perturb by 44%: capped at max_step = 10%, A and B of 1000
    realizations lie within 4.5 of their standard errors of the rate equations' (uncapped,
    A was 18 standard errors off)."""
    from coarseframe.jacobian import FiniteDifference

    x, p = np.array([0.625, 2.886]), 5.89
    ssa = ReactionNetworkSSA(realizations=1000)
    with CoarseTimestepper(ssa, seed=3, executor="serial") as phi, \
            CoarseTimestepper(ReactionNetworkODE()) as exact:
        reference = FiniteDifference().estimate(exact, x, p)
        estimate = FiniteDifference().estimate(phi, x, p)
    assert estimate.h_p == pytest.approx(0.1 * p, rel=0.01)
    z = np.append((estimate.A - reference.A).ravel() / estimate.A_stderr.ravel(),
                  (estimate.B - reference.B) / estimate.B_stderr)
    assert np.all(np.abs(z) < 4.5), z
