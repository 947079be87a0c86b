"""CoarseTimestepper: ensemble statistics, seeding across executors, input checks."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import attrs
import numpy as np
import pytest

from coarseframe import CoarseTimestepper, InputError, Seed, SimulatorError
from coarseframe.observe import Collect
from coarseframe.testing import assert_timestepper_conforms


@attrs.frozen
class NoisyShift:
    """x -> x + p + N(0, 1) per component (m = 2), for exact ensemble statistics."""

    fail_with: float | None = None
    coarse_names = ("a", "b")
    coarse_bounds = ((-10.0, 10.0), (-10.0, 10.0))
    parameter = "p"
    parameter_bounds = (-5.0, 5.0)
    parameter_default = 0.0
    horizon = 1.0
    stochastic = True
    realizations = 400

    def lift(self, x, p, rng):
        return np.array(x)

    def evolve(self, state, p, horizon, rng):
        if self.fail_with is not None:
            return np.full(2, self.fail_with)
        return state + p + rng.standard_normal(2)

    def restrict(self, state):
        return state


def test_mean_and_standard_error_are_those_of_the_ensemble():
    phi = CoarseTimestepper(NoisyShift(), seed=5, executor="serial")
    step = phi([1.0, -1.0], 0.5)
    assert step.samples.shape == (400, 2)
    np.testing.assert_allclose(step.mean, step.samples.mean(axis=0))
    np.testing.assert_allclose(step.stderr, step.samples.std(axis=0, ddof=1) / 20)
    # the true mean is x + p and the true stderr is 1/sqrt(400) = 0.05
    assert np.all(np.abs(step.mean - [1.5, -0.5]) < 4.5 * 0.05)
    assert np.all(np.abs(step.stderr - 0.05) < 4.5 * 0.05 / np.sqrt(2 * 399))


@pytest.mark.parametrize("executor", ["threads", "processes", ThreadPoolExecutor(3)])
def test_same_seed_same_numbers_whatever_the_executor(executor):
    with CoarseTimestepper(NoisyShift(), seed=11, executor="serial") as serial:
        reference = [serial([0.1, 0.2], 0.3), serial([0.1, 0.2], 0.3)]
    with CoarseTimestepper(NoisyShift(), seed=11, executor=executor, workers=3) as parallel:
        steps = [parallel([0.1, 0.2], 0.3), parallel([0.1, 0.2], 0.3)]
    assert steps == reference
    assert not np.array_equal(steps[0].mean, steps[1].mean)  # successive calls draw anew


@attrs.frozen
class BlockShift(NoisyShift):
    """NoisyShift's realizations in one ``run_realizations`` call, each drawing what the
    per-realization path draws from its own seed; ``rows`` cuts the answer (a broken one)."""

    rows: int | None = None

    def run_realizations(self, x, p, horizon, seed, indices):
        if self.fail_with is not None:
            return np.full((len(indices), 2), self.fail_with)
        out = np.array([x + p + np.random.default_rng(seed.realization(i)).standard_normal(2)
                        for i in indices])
        return out if self.rows is None else out[:self.rows]


@pytest.mark.parametrize("executor", ["serial", "threads", "processes"])
def test_a_model_may_run_its_realizations_in_one_call(executor):
    with CoarseTimestepper(NoisyShift(), seed=11, executor="serial") as serial:
        reference = serial([0.1, 0.2], 0.3)
    with CoarseTimestepper(BlockShift(), seed=11, executor=executor, workers=3) as phi:
        assert phi([0.1, 0.2], 0.3) == reference
        assert phi.blocks == (0 if executor == "serial" else 3)


def test_a_block_of_the_wrong_shape_is_a_simulator_error():
    phi = CoarseTimestepper(BlockShift(rows=1), executor="serial")
    with pytest.raises(SimulatorError, match=r"run_realizations\(\) must return an array of "
                                             r"shape \(400, 2\) .*, got \(1, 2\), in "
                                             r"realizations 0\.\.399"):
        phi([0.0, 0.0], 0.0)
    with pytest.raises(SimulatorError, match=r"restrict\(\) returned a = nan, not a finite "
                                             r"number, in realization 0"):
        CoarseTimestepper(BlockShift(fail_with=np.nan), executor="serial")([0.0, 0.0], 0.0)


@attrs.frozen
class CountedShift(NoisyShift):
    """NoisyShift whose realizations say they simulated a Poisson number of events (``bad``:
    it says something that is not a count)."""

    bad: object = None

    def evolve_counted(self, state, p, horizon, rng):
        events = int(rng.poisson(50.0)) if self.bad is None else self.bad
        return self.evolve(state, p, horizon, rng), events


@pytest.mark.parametrize("executor", ["serial", "threads", "processes"])
def test_the_events_a_model_counts_are_summed_per_coarse_step(executor):
    """Whatever the executor's split, each step's events are its realizations' counts summed
    (each realization's drawn from its own stream), and the timestepper keeps the total; a
    model without ``evolve_counted`` reports 0."""
    seed = Seed(11, (0,))
    expected = sum(int(np.random.default_rng(seed.realization(i)).poisson(50.0))
                   for i in range(400))
    with CoarseTimestepper(CountedShift(), executor=executor, workers=3) as phi:
        first = phi([0.1, 0.2], 0.3, seed=seed)
        second = phi([0.1, 0.2], 0.3)
    assert first.events == expected
    assert phi.events == first.events + second.events and second.events != first.events
    assert CoarseTimestepper(NoisyShift(), executor="serial")([0.1, 0.2], 0.3).events == 0


@pytest.mark.parametrize("bad", [-1, 2.5, "12"])
def test_an_event_count_that_is_not_one_is_a_simulator_error(bad):
    with pytest.raises(SimulatorError, match=r"evolve_counted\(\) must return \(state, events\)"):
        CoarseTimestepper(CountedShift(bad=bad), executor="serial")([0.0, 0.0], 0.0)
    with pytest.raises(AssertionError, match=r"events a non-negative integer; got events"):
        assert_timestepper_conforms(CountedShift(bad=bad), [0.0, 0.0], 0.0)
    assert_timestepper_conforms(CountedShift(), [0.0, 0.0], 0.0)


def test_kmc_same_seed_across_executors(kmc_factory):
    model = kmc_factory(sites=5000, realizations=7)
    results = []
    for executor in ("serial", "threads", "processes"):
        with CoarseTimestepper(model, seed=3, executor=executor) as phi:
            results.append(phi([0.4], 4.0))
    assert results[0] == results[1] == results[2]


def test_reusing_a_seed_gives_common_random_numbers():
    phi = CoarseTimestepper(NoisyShift(), seed=2, executor="serial")
    seed = phi.next_seed()
    base, shifted = phi([0.0, 0.0], 0.0, seed=seed), phi([1.0, 1.0], 0.0, seed=seed)
    np.testing.assert_allclose(shifted.samples - base.samples, 1.0)
    assert seed == Seed(2, (0,))


def test_deterministic_model_runs_inline_with_zero_stderr(ode):
    phi = CoarseTimestepper(ode)
    step = phi([0.3], 2.0)
    assert step.realizations == 1 and step.stderr.tolist() == [0.0]


@pytest.mark.parametrize(("x", "p", "message"), [
    ([0.1], 0.0, r"x must have 2 component\(s\) \(a, b\)"),
    ([11.0, 0.0], 0.0, r"a = 11.0 is outside the accepted range \[-10.0, 10.0\]"),
    ([0.0, np.nan], 0.0, r"b = nan is not a finite number"),
    ([0.0, 0.0], 6.0, r"p = 6.0 is outside the accepted range \[-5.0, 5.0\]"),
    ([0.0, 0.0], "x", r"p must be a real number"),
])
def test_bad_state_or_parameter_is_named(x, p, message):
    with pytest.raises(InputError, match=message):
        CoarseTimestepper(NoisyShift(), executor="serial")(x, p)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"realizations": 0}, "realizations = 0 must be an integer of at least 1"),
    ({"realizations": 2.5}, "realizations = 2.5 must be an integer"),
    ({"workers": 0}, "workers = 0 must be an integer of at least 1"),
    ({"seed": True}, "seed = True must be a non-negative integer"),
    ({"horizon": 0.0}, r"horizon T = 0.0 is outside the accepted range \(0.0, inf\)"),
    ({"seed": -1}, "seed = -1 must be a non-negative integer"),
    ({"executor": "gpu"}, "executor = 'gpu'; accepted"),
])
def test_bad_configuration_is_named(kwargs, message):
    with pytest.raises(InputError, match=message):
        CoarseTimestepper(NoisyShift(), **kwargs)


def test_non_finite_output_is_a_simulator_error():
    phi = CoarseTimestepper(NoisyShift(fail_with=np.nan), executor="serial")
    with pytest.raises(SimulatorError,
                       match=r"restrict\(\) returned a = nan, not a finite number, in realization 0"):
        phi([0.0, 0.0], 0.0)


def test_observers_see_every_call():
    seen = Collect()
    phi = CoarseTimestepper(NoisyShift(), executor="serial", observers=[seen])
    step = phi([0.0, 0.0], 0.0)
    assert seen.records == [("coarse_step", step)]


def test_dask_executor_gives_the_same_numbers(kmc_factory):
    """Ensembles beyond one machine: a Dask cluster's executor, same seed, same numbers."""
    distributed = pytest.importorskip("distributed")
    model = kmc_factory(sites=3000, realizations=6)
    with CoarseTimestepper(model, seed=8, executor="serial") as serial:
        reference = serial([0.45], 4.2)
    with distributed.Client(processes=False, n_workers=2, threads_per_worker=1,
                            dashboard_address=None) as client:
        with CoarseTimestepper(model, seed=8, executor=client.get_executor(),
                               workers=3) as clustered:
            assert clustered([0.45], 4.2) == reference


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_worker_processes_die_with_a_killed_parent():
    script = (
        "import multiprocessing, sys, time\n"
        "from coarseframe import CoarseTimestepper, Registry\n"
        "model = Registry().create('timestepper', 'no-oxidation-kmc', sites=1000, "
        "realizations=4)\n"
        "phi = CoarseTimestepper(model, seed=1, executor='processes', workers=2)\n"
        "phi([0.4], 4.0)\n"
        "print(' '.join(str(p.pid) for p in multiprocessing.active_children()), flush=True)\n"
        "time.sleep(60)\n")
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    workers = [int(pid) for pid in child.stdout.readline().split()]
    assert workers
    child.send_signal(signal.SIGKILL)
    child.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split()[2] != "Z"
    except FileNotFoundError:
        return False
