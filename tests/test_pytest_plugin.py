"""The pytest plugin as a plugin author meets it: a test file using its fixtures, run by pytest
in an environment where coarseframe, the NO plugins and a fake distribution are installed."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

FAKES = Path(__file__).with_name("reference_fakes.py")

AUTHOR_TESTS = '''
import pytest


def test_installed_models_are_listed(coarseframe_registry, coarseframe_timestepper_names):
    assert {"fake-mean", "fake-right", "fake-biased", "no-oxidation-kmc",
            "no-oxidation-ode"} <= set(coarseframe_timestepper_names)
    assert coarseframe_registry.get("timestepper", "fake-right").distribution == "fake-models"


def test_pairs(coarseframe_reference_pairs):
    assert coarseframe_reference_pairs == sorted(coarseframe_reference_pairs)
    assert {("fake-biased", "fake-mean"), ("fake-right", "fake-mean"),
            ("no-oxidation-kmc", "no-oxidation-ode")} <= set(coarseframe_reference_pairs)


def test_reference_agreement(coarseframe_reference_check):
    coarseframe_reference_check()


@pytest.mark.parametrize("coarseframe_reference_model", ["fake-right"])
def test_one_model_chosen_by_hand(coarseframe_reference_check):
    assert len(coarseframe_reference_check([([0.5], 1.0)], seed=2)) == 1
'''


@pytest.fixture
def installed(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> pytest.Pytester:
    """A fake distribution ``fake-models`` on the path, found through its entry point like any
    installed plugin (only subprocess runs see it: the metadata lives on PYTHONPATH)."""
    site = pytester.mkdir("site")
    (site / "fake_models.py").write_text(FAKES.read_text())
    info = site / "fake_models-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-models\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[coarseframe]\nfake = fake_models\n")
    monkeypatch.setenv("PYTHONPATH", str(site))
    pytester.makeini("""
        [pytest]
        coarseframe_reference_params =
            fake-right rate=2.0
            no-oxidation-kmc sites=10000 realizations=40
            co-oxidation-kmc sites=10000 realizations=40
    """)
    return pytester


def test_author_tests_pass_and_a_biased_model_fails_readably(installed: pytest.Pytester) -> None:
    installed.makepyfile(test_author=AUTHOR_TESTS)
    result = installed.runpytest_subprocess("-p", "no:cacheprovider", "-rf")
    outcomes = result.parseoutcomes()  # other installed plugins' pairs add passing checks
    assert outcomes.get("failed") == 1 and outcomes.get("passed", 0) >= 5, outcomes
    result.stdout.fnmatch_lines([
        "E * AssertionError: timestepper 'fake-biased' "
        "(defaults, seed 0) against its reference_model 'fake-mean': stochastic mean off the "
        "reference by more than 4.5 standard errors: x=(0.25,), p=0.5: mean (*) ± (*) vs "
        "(*) (* sigma)*",
        "FAILED test_author.py::test_reference_agreement[[]fake-biased[]]*",
    ])
    result.stdout.no_fnmatch_line("*FAILED*fake-right*")
    result.stdout.no_fnmatch_line("*FAILED*no-oxidation-kmc*")


def test_bad_parameter_line_is_a_usage_error(installed: pytest.Pytester) -> None:
    installed.makeini("""
        [pytest]
        coarseframe_reference_params = fake-right rate
    """)
    installed.makepyfile(test_author=AUTHOR_TESTS)
    result = installed.runpytest_subprocess("-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*coarseframe_reference_params: 'fake-right rate': --set "
                                 "expects name=value, got 'rate'*"])


def test_a_suite_not_using_the_fixtures_loads_no_coarseframe_plugin(
        installed: pytest.Pytester) -> None:
    """The plugin stays idle: no registry is built, so no installed plugin is imported."""
    installed.makeconftest('''
        import sys

        def pytest_terminal_summary(terminalreporter):
            loaded = sorted(m for m in ("fake_models", "coarseframe.testing",
                                        "coarseframe_no_oxidation_kmc") if m in sys.modules)
            terminalreporter.write_line(f"loaded: {loaded}")
    ''')
    installed.makepyfile(test_plain="def test_plain():\n    assert True\n")
    result = installed.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["loaded: []"])
