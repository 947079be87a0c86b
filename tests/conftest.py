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


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem: pytest.Function) -> bool | None:
    """A test marked ``written_kernel`` runs under the BLAS kernels its log was written with
    (see tests/blas_kernel.py)."""
    if pyfuncitem.get_closest_marker("written_kernel") is None:
        return None
    from blas_kernel import run_in_written_kernel

    return True if run_in_written_kernel(pyfuncitem) else None
