"""Fault suite for execution and input (issue 11): hostile command lines, misbehaving plugins,
simulators that hang (every executor's timeout), Ctrl-C, outputs outside declared bounds."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import coarseframe
from coarseframe import Registry, make_plugin_manager
from coarseframe.cli import main
from coarseframe.coarse import CoarseTimestepper, step_timeout
from coarseframe.errors import InputError, PluginError, SimulatorError

ODE, KMC = "no-oxidation-ode", "no-oxidation-kmc"
FIG3 = ["--from", "0.4657,3.985", "--to", "0.4920,3.9617"]

# -- hostile command lines ----------------------------------------------------------------

HOSTILE = [
    (["step", ODE, "--x", "nan"], "argument --x: expected finite numbers"),
    (["step", ODE, "--x", "inf"], "argument --x: expected finite numbers"),
    (["step", ODE, "--x", "abc"], "argument --x: expected comma-separated numbers"),
    (["step", ODE, "--x", "0.5,0.2"], "x must have 1 component(s)"),
    (["step", ODE, "--x", "0.5", "--p", "inf"], "argument --p: expected a finite number"),
    (["step", ODE, "--x", "0.5", "--p", "nan"], "argument --p: expected a finite number"),
    (["step", ODE, "--x", "0.5", "--p=-inf"], "argument --p: expected a finite number"),
    (["step", ODE, "--x", "0.5", "--p", "1e12"], "kr = 1000000000000.0 is outside the accepted"),
    (["step", ODE, "--x", "0.5", "--set", "kr=nan"], "kr = nan is not a finite number"),
    (["step", ODE, "--x", "0.5", "--set", "T=inf"], "T = inf is not a finite number"),
    (["step", ODE, "--x", "0.5", "--set", "alpha=-inf"], "alpha = -inf is not a finite number"),
    (["step", KMC, "--x", "0.5", "--set", "sites=inf"], "sites must be an integer, got inf"),
    (["step", KMC, "--x", "0.5", "--set", "realizations=nan"], "realizations must be an integer"),
    (["step", ODE, "--x", "0.5", "--timeout", "0"], "argument --timeout: must be a positive"),
    (["step", ODE, "--x", "0.5", "--timeout", "nan"], "argument --timeout: expected a finite"),
    (["step", ODE, "--x", "0.5", "--timeout", "-3"], "argument --timeout: must be a positive"),
    (["step", ODE, "--x", "0.5", "--timeout", "soon"], "argument --timeout: expected a number"),
    (["step", ODE, "--x", "0.5", "--seed", "-1"], "seed = -1 must be a non-negative integer"),
    (["step", ODE, "--x", "0.5", "--seed", "1.5"], "argument --seed: invalid int value"),
    (["step", ODE, "--x", "0.5", "--executor", "gpu"], "argument --executor: invalid choice"),
    (["step"], "the following arguments are required: MODEL, --x"),
    (["explode"], "argument COMMAND: invalid choice: 'explode'"),
    (["trace", ODE, "--option", "bounded_end=maybe"],
     "bounded_end must be true or false, got 'maybe'"),
    (["estimate", ODE, "--x", "0.5", "--points", "0"], "points = 0 is outside"),
    (["point", ODE, *FIG3, "--step", "0"], "argument --step: must be a positive number"),
    (["point", ODE, *FIG3, "--step", "nan"], "argument --step: expected a finite number"),
    (["point", ODE, *FIG3, "--step", "inf"], "argument --step: expected a finite number"),
    (["point", ODE, *FIG3, "--step", "-0.025"], "argument --step: must be a positive number"),
    (["point", ODE, *FIG3, "--step", "0.025", "--poles", "0.9,0.8,0.7"],
     "--poles: 3 poles given, but the augmented model of no-oxidation-ode has m + 1 = 2"),
    (["point", ODE, *FIG3, "--step", "0.025", "--poles", "0.9,nan"],
     "argument --poles: expected finite numbers"),
    (["point", ODE, "--from", "nan,3.9", "--to", "0.49,3.96", "--step", "0.025"],
     "argument --from: expected finite numbers"),
    (["trace", ODE, "--option", "step=nan"], "step = nan is not a finite number"),
    (["trace", ODE, "--option", "step_min=2"], "step_min = 2 must not exceed step_max = 1.4"),
    (["trace", ODE, "--option", "step=2"], "step = 2 must not exceed step_max"),
    (["trace", ODE, "--option", "step=0.001"], "step_min = 0.01 (the default) must not exceed "
                                               "step = 0.001"),
    (["trace", ODE, "--option", "settle_window=50"], "settle_window = 50 must not exceed "
                                                     "max_iterations"),
    (["trace", ODE, "--option", "max_turn=nan"], "max_turn = nan is not a finite number"),
    (["trace", ODE, "--p-range", "5", "2"], "must have lo < hi"),
    (["trace", ODE, "--p-range", "nan", "5"], "argument --p-range: expected a finite number"),
    (["trace", ODE, "--p-range", "-1", "5"], "reaches outside the accepted range of kr"),
    (["trace", ODE, "--p-range", "2", "1e6"], "reaches outside the accepted range of kr"),
    (["trace", ODE, "--option", "p_range=2,inf"], "p_range = (2.0, inf) must be finite"),
    (["trace", "reaction-network"], "reaction-network declares no trace_range: give the window "
                                    "to trace with --p-range LO HI (a1 accepts [0.0, inf))"),
    (["trace", ODE, "--option", "poles=0.1,0.05,0.02"], "--option poles: 3 poles given"),
    (["trace", ODE, "--p-start", "inf"], "argument --p-start: expected a finite number"),
    (["trace", ODE, "--from", "0.4,4", "--to", "0.4,inf"], "argument --to: expected finite"),
    (["resume", "missing.mcap", "--timeout", "0"], "argument --timeout: must be a positive"),
]


@pytest.mark.parametrize(("argv", "message"), HOSTILE, ids=[" ".join(a) for a, _ in HOSTILE])
def test_hostile_command_lines_are_one_line_errors(argv, message, capsys, tmp_path,
                                                   monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written; if it is, not into the repository
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("coarseframe: error:"), err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not any(tmp_path.iterdir()), "a refused command must not leave files behind"


def test_point_prints_the_poles_it_placed(capsys):
    """One pole given for the two modes: the printed poles are the ones used, not the input."""
    assert main(["point", ODE, *FIG3, "--step", "0.025", "--poles", "0.9"]) == 0
    assert "poles [0.9, 0.45] (1 added by halving the last) -> K" in capsys.readouterr().out


def test_a_huge_parameter_no_longer_hangs_the_ode(capsys):
    started = time.monotonic()
    assert main(["step", ODE, "--x", "0.5", "--set", "T=1e6"]) == 2
    assert time.monotonic() - started < 10
    assert "at most 1e+07 are taken" in capsys.readouterr().err


# -- models that misbehave ----------------------------------------------------------------

RELEASE = threading.Event()
"""Set at the end of the timeout tests, so abandoned threads finish."""


class Unit:
    """x -> x + noise, on [0, 1]; subclasses misbehave in one way each."""

    coarse_names = ("a",)
    coarse_bounds = ((0.0, 1.0),)
    parameter = "p"
    parameter_bounds = (0.0, 1.0)
    parameter_default = 0.5
    horizon = 1.0
    stochastic = True
    realizations = 4

    def lift(self, x, p, rng):
        return np.array(x, dtype=float)

    def evolve(self, state, p, horizon, rng):
        return np.clip(state + 0.01 * rng.standard_normal(state.shape), 0.0, 1.0)

    def restrict(self, state):
        return state


class Hangs(Unit):
    """Hangs in evolve for p > 0.8 (until released, at most 30 s)."""

    def evolve(self, state, p, horizon, rng):
        deadline = time.monotonic() + 30
        while p > 0.8 and not RELEASE.is_set() and time.monotonic() < deadline:
            time.sleep(0.02)
        return super().evolve(state, p, horizon, rng)


class DeclaresTimeout(Hangs):
    step_timeout = 0.5


class Overshoots(Unit):
    def __init__(self, value):
        self.value = value

    def restrict(self, state):
        return np.array([self.value])


class Exits(Unit):
    def evolve(self, state, p, horizon, rng):
        sys.exit(3)


class Dies(Unit):
    def evolve(self, state, p, horizon, rng):
        os._exit(9)


class LiftsNothing(Unit):
    def lift(self, x, p, rng):
        return None


class Talks(Unit):
    def restrict(self, state):
        return "high"


@pytest.mark.parametrize("executor", ["serial", "processes", "threads", "custom"])
def test_every_executor_enforces_the_timeout(executor):
    pool = ThreadPoolExecutor(2) if executor == "custom" else None
    try:
        with CoarseTimestepper(Hangs(), seed=1, workers=2, timeout=0.5, name="hangs",
                               executor=pool or executor) as phi:
            started = time.monotonic()
            with pytest.raises(SimulatorError, match=r"'hangs' did not finish a coarse step "
                               r"within the timeout of 0.5 s at x=\[0.5\], p=0.9"):
                phi([0.5], 0.9)
            assert time.monotonic() - started < 3
            if executor != "custom":  # a fresh pool or worker takes the next call
                assert phi([0.5], 0.5).mean.shape == (1,)
    finally:
        RELEASE.set()
        if pool is not None:
            pool.shutdown()
        RELEASE.clear()


def test_timeout_comes_from_the_model_and_the_cli_override_wins():
    with CoarseTimestepper(DeclaresTimeout(), executor="serial") as phi:
        assert phi.timeout == 0.5
        with pytest.raises(SimulatorError, match="timeout of 0.5 s"):
            phi([0.5], 0.9)
    with step_timeout(2.0):
        assert CoarseTimestepper(DeclaresTimeout(), executor="serial").timeout == 2.0
    with step_timeout(None):
        assert CoarseTimestepper(DeclaresTimeout(), executor="serial").timeout is None
    assert CoarseTimestepper(Unit(), executor="serial").timeout is None  # the default


def test_a_bad_declared_timeout_names_the_model():
    class Bad(Unit):
        step_timeout = -1

    with pytest.raises(SimulatorError, match=r"'bad' declares step_timeout = -1 is outside"):
        CoarseTimestepper(Bad(), name="bad")
    with pytest.raises(InputError, match="timeout = nan is not a finite number"):
        CoarseTimestepper(Unit(), timeout=float("nan"))


def test_same_seed_same_numbers_with_a_timeout():
    """The isolated serial worker draws the same numbers as the inline one."""
    with CoarseTimestepper(Unit(), seed=4, executor="serial") as inline:
        expected = inline([0.5], 0.5).samples
    for executor in ("serial", "processes", "threads"):
        with CoarseTimestepper(Unit(), seed=4, executor=executor, timeout=30,
                               workers=3) as phi:
            np.testing.assert_array_equal(phi([0.5], 0.5).samples, expected)


@pytest.mark.parametrize(("model", "message"), [
    (Overshoots(2.0), r"restrict\(\) returned a = 2.0, outside its declared coarse_bounds "
                      r"\[0.0, 1.0\], in realization \d at x=\[0.5\], p=0.5"),
    (Overshoots(-0.5), r"restrict\(\) returned a = -0.5, outside its declared coarse_bounds"),
    (Overshoots(float("inf")), r"restrict\(\) returned a = inf, not a finite number"),
    (Talks(), r"restrict\(\) returned 'high' \(str\), not 1 number\(s\)"),
    (LiftsNothing(), r"evolve\(\) \(given a NoneType\) failed in realization \d"),
    (Exits(), r"evolve\(\) \(given a ndarray\) failed .*SystemExit: the plugin called "
              r"sys.exit\(3\)"),
])
@pytest.mark.parametrize("executor", ["serial", "processes"])
def test_bad_plugin_output_is_a_simulator_error_naming_the_plugin(model, message, executor):
    with CoarseTimestepper(model, seed=1, executor=executor, workers=2, name="bad") as phi:
        with pytest.raises(SimulatorError, match=rf"timestepper 'bad': {message}"):
            phi([0.5], 0.5)


def test_rounding_past_a_bound_is_tolerated_and_clipped():
    with CoarseTimestepper(Overshoots(1.0 + 1e-12), executor="serial") as phi:
        assert phi([0.5], 0.5).mean[0] == 1.0


def test_a_worker_that_dies_is_a_simulator_error():
    with CoarseTimestepper(Dies(), executor="processes", workers=2, name="dies") as phi:
        with pytest.raises(SimulatorError, match="'dies': a worker died during a coarse step"):
            phi([0.5], 0.5)


class HalfHangs(Unit):
    """Realizations whose first draw is below 1/2 hang, the others raise."""

    def evolve(self, state, p, horizon, rng):
        if rng.random() < 0.5:
            time.sleep(60)
        raise RuntimeError("broken")


def test_a_failed_call_does_not_wait_for_its_hung_blocks():
    """Realization 0 (first block) hangs, realization 1 (second block) fails: the call
    raises at once and the hung worker is stopped, with no timeout set."""
    def first_draw(seed, index):
        return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, index))).random()

    seed = next(s for s in range(100) if first_draw(s, 0) < 0.5 <= first_draw(s, 1))
    with CoarseTimestepper(HalfHangs(), seed=seed, executor="processes", workers=2) as phi:
        started = time.monotonic()
        with pytest.raises(SimulatorError, match="RuntimeError: broken"):
            phi([0.5], 0.5)
        assert time.monotonic() - started < 5
        assert phi._pool is None  # stopped; the next call gets a fresh pool


def test_malformed_declarations_are_refused():
    class NoBounds(Unit):
        coarse_bounds = ((1.0, 0.0),)

    with pytest.raises(SimulatorError, match="'nb' declares coarse_bounds"):
        CoarseTimestepper(NoBounds(), name="nb")


# -- plugins that misbehave ---------------------------------------------------------------

def _plugin(hook):
    """A plugin object whose coarseframe_timesteppers hook is ``hook``."""
    return type("Fake", (), {"coarseframe_timesteppers": coarseframe.hookimpl(
        staticmethod(hook))})()


class Crash(BaseException):
    pass


def _raise(exc):
    def hook():
        raise exc
    return hook


def test_faulty_hooks_are_reported_and_skipped():
    good = _plugin(lambda: {"unit": Unit})
    bad = [_plugin(_raise(SystemExit(3))), _plugin(_raise(Crash("odd"))),
           _plugin(_raise(RuntimeError("boom"))), _plugin(lambda: ["not", "a", "mapping"]),
           _plugin(lambda: {"": Unit, "ok-name": 42})]
    registry = Registry(make_plugin_manager(load_entrypoints=False, plugins=[*bad, good]))
    assert registry.names("timestepper") == ["unit"]
    errors = " | ".join(f.error for f in registry.failures)
    for fragment in ("called sys.exit(3)", "Crash: odd", "RuntimeError: boom",
                     "must return a mapping", "is not a name and a factory"):
        assert fragment in errors


def test_ctrl_c_in_a_hook_is_not_swallowed():
    with pytest.raises(KeyboardInterrupt):
        Registry(make_plugin_manager(load_entrypoints=False,
                                     plugins=[_plugin(_raise(KeyboardInterrupt()))]))


def test_builtins_win_a_clash_whatever_the_hook_order():
    class Pushy:
        @coarseframe.hookimpl(tryfirst=True)
        def coarseframe_continuators(self):
            return {"feedback": Unit}

    registry = Registry(make_plugin_manager(load_entrypoints=False, plugins=[Pushy()]))
    assert registry.get("continuator", "feedback").distribution == "coarseframe"
    [failure] = registry.failures
    assert "already provided by plugin 'coarseframe.builtin' (coarseframe" in failure.error
    assert "no distribution, third-party plugin) offers it too: using the former" in \
        failure.error


def test_a_factory_that_exits_is_a_plugin_error():
    def exiting(**params):
        raise SystemExit(3)

    registry = Registry(make_plugin_manager(load_entrypoints=False,
                                            plugins=[_plugin(lambda: {"exits": exiting})]))
    with pytest.raises(PluginError, match=r"timestepper 'exits' \(plugin .*\) could not be "
                                          r"built: SystemExit: the plugin called sys.exit\(3\)"):
        registry.create("timestepper", "exits")


def _distribution(root: Path, name: str, entry_points: dict[str, str],
                  modules: dict[str, str]) -> None:
    """A minimal installed distribution: a dist-info with an entry_points.txt, and modules."""
    info = root / f"{name.replace('-', '_')}-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    lines = "".join(f"{k} = {v}\n" for k, v in entry_points.items())
    (info / "entry_points.txt").write_text(f"[coarseframe]\n{lines}")
    for module, source in modules.items():
        (root / f"{module}.py").write_text(textwrap.dedent(source))


TWIN = """
    import coarseframe
    from tests.test_faults_exec import Unit

    @coarseframe.hookimpl
    def coarseframe_timesteppers():
        return {"twin": Unit, "no-oxidation-kmc": Unit}
"""


@pytest.fixture
def third_parties(tmp_path, monkeypatch):
    """Installed third-party plugins: one exits at import, one reuses a shipped entry-point
    name, two offer the same component (and one a shipped model's name)."""
    _distribution(tmp_path, "aaa-impostor", {"no-oxidation-ode": "cf_fault_impostor"},
                  {"cf_fault_impostor": TWIN})
    _distribution(tmp_path, "zzz-exits", {"exits": "cf_fault_exits"},
                  {"cf_fault_exits": "import sys\nsys.exit(3)\n"})
    _distribution(tmp_path, "ccc-twin", {"twin-c": "cf_fault_twin_c"}, {"cf_fault_twin_c": TWIN})
    _distribution(tmp_path, "bbb-twin", {"twin-b": "cf_fault_twin_b"}, {"cf_fault_twin_b": TWIN})
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    for module in ("cf_fault_impostor", "cf_fault_exits", "cf_fault_twin_c", "cf_fault_twin_b"):
        sys.modules.pop(module, None)


@pytest.mark.usefixtures("third_parties")
def test_real_entry_points_isolated_with_a_fixed_precedence():
    registry = Registry()
    assert registry.get("timestepper", ODE).distribution == "coarseframe-no-oxidation-ode"
    assert registry.get("timestepper", KMC).distribution == "coarseframe-no-oxidation-kmc"
    assert registry.get("timestepper", "twin").distribution == "bbb-twin"  # by name, not order
    errors = {name: " | ".join(f.error for f in registry.failures if f.name == name)
              for name in {f.name for f in registry.failures}}
    assert "called sys.exit(3)" in errors["exits"] and "zzz-exits 1.0" in errors["exits"]
    assert ("entry point 'no-oxidation-ode' of aaa-impostor 1.0 clashes with plugin "
            "'no-oxidation-ode' (coarseframe-no-oxidation-ode 0.1.0, shipped plugin); "
            "using the latter") in errors[ODE]
    assert ("timestepper name 'twin' is already provided by plugin 'twin-b' (bbb-twin 1.0, "
            "third-party plugin); plugin 'twin-c' (ccc-twin 1.0, third-party plugin) offers it "
            "too: using the former") in errors["twin-c"]
    assert "'no-oxidation-kmc' is already provided by plugin 'no-oxidation-kmc' " \
           "(coarseframe-no-oxidation-kmc" in errors["twin-b"]


@pytest.mark.usefixtures("third_parties")
def test_plugins_command_reports_the_faults_and_still_lists(capsys):
    assert main(["plugins"]) == 0
    out, err = capsys.readouterr()
    assert ODE in out and "twin" in out
    assert "failed: plugin 'exits'" in err and "Traceback" not in out + err


# -- Ctrl-C ---------------------------------------------------------------------------------

HANG_PLUGIN = """
    import os, time
    import coarseframe
    from tests.test_faults_exec import Unit

    class Hang(Unit):
        def evolve(self, state, p, horizon, rng):
            open(os.environ["CF_HANG_MARK"], "a").close()
            while True:
                time.sleep(0.05)

    @coarseframe.hookimpl
    def coarseframe_timesteppers():
        return {"hang": Hang}
"""
REPOSITORY = Path(__file__).resolve().parents[1]


def _alive(pid: str) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("extra", [["--executor", "processes"], ["--executor", "threads"],
                                   ["--executor", "serial", "--timeout", "600"]],
                         ids=["processes", "threads", "serial-isolated"])
def test_ctrl_c_stops_the_trace_and_its_workers_within_a_second(tmp_path, extra):
    _distribution(tmp_path, "cf-hang", {"hang": "cf_fault_hang"}, {"cf_fault_hang": HANG_PLUGIN})
    mark = tmp_path / "evolving"
    path = os.pathsep.join([str(tmp_path), str(REPOSITORY), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path, CF_HANG_MARK=str(mark))
    process = subprocess.Popen(
        [sys.executable, "-m", "coarseframe", "trace", "hang", "--quiet", "--p-range", "0.1",
         "0.9", "--out", str(tmp_path / "hang.mcap"), *extra],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # even if we ignore it
    try:
        deadline = time.monotonic() + 60
        while not mark.exists() and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        assert mark.exists(), process.communicate(timeout=5)
        time.sleep(0.2)
        children = subprocess.run(["pgrep", "-P", str(process.pid)], capture_output=True,
                                  text=True, check=False).stdout.split()
        started = time.monotonic()
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=10)
        assert time.monotonic() - started < 2.0
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130
    assert err.startswith("coarseframe: interrupted") and err.count("\n") == 1  # one line
    if "threads" not in extra:
        assert children, "the workers should have been running"
    time.sleep(0.3)
    assert not [pid for pid in children if _alive(pid)]
