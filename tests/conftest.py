"""Shared fixtures: a clean registry with the installed plugins, and the two shipped models."""

from __future__ import annotations

import pytest

from coarseframe import Registry


@pytest.fixture(scope="session")
def registry() -> Registry:
    return Registry()


@pytest.fixture(scope="session")
def ode(registry):
    return registry.create("timestepper", "no-oxidation-ode")


@pytest.fixture
def kmc_factory(registry):
    def make(**params):
        return registry.create("timestepper", "no-oxidation-kmc", **params)
    return make
