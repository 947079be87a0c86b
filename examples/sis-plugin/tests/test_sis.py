"""The SIS plugin checked with coarseframe's own test helpers."""

from functools import partial

from coarseframe_sis.model import SIS, mean_field

from coarseframe.testing import (
    assert_consistent_with,
    assert_stderr_scaling,
    assert_timestepper_conforms,
)


def test_conforms():
    assert_timestepper_conforms(SIS(), [0.3], 2.0)


def test_mean_matches_mean_field():
    model = SIS(population=20_000, realizations=40)
    states = [([0.1], 1.5), ([0.5], 2.0), ([0.8], 3.0)]
    assert_consistent_with(model, partial(mean_field, gamma=model.gamma, horizon=model.T),
                           states, seed=1, executor="serial")


def test_stderr_scaling():
    assert_stderr_scaling(lambda n: SIS(population=n, realizations=40), [2_000, 8_000],
                          [0.5], 2.0, seed=2, executor="serial")


def test_plugin_registers_its_timestepper():
    import coarseframe_sis.plugin as plugin

    from coarseframe import Registry, make_plugin_manager

    registry = Registry(make_plugin_manager(load_entrypoints=False, plugins=[plugin]))
    assert "sis" in registry.names("timestepper")
    assert registry.create("timestepper", "sis", population=50).population == 50
