"""Observables: one number of a coarse state, with its error propagated from the state's."""

from __future__ import annotations

import numpy as np
import pytest

from coarseframe.errors import InputError
from coarseframe.observable import Observable

NAMES = ("c[1]", "c[2]", "T[1]", "T[2]")
X = np.array([0.2, 0.5, 3.0, 7.0])


@pytest.mark.parametrize("text, value, label", [
    ("T[1]", 3.0, "T[1]"), (1, 0.5, "c[2]"), ("2", 3.0, "T[1]"), ("max", 7.0, "max"),
    ("min:T", 3.0, "min T"), ("mean:c", 0.35, "mean c"), ("norm", float(np.linalg.norm(X)),
                                                          "norm")])
def test_values_and_labels(text, value, label):
    observable = Observable.parse(text, NAMES)
    assert observable.value(X) == pytest.approx(value) and observable.label == label


def test_stderr_is_propagated_through_the_gradient():
    """Against finite differences of the value and the delta method with a full covariance."""
    rng = np.random.default_rng(4)
    root = rng.standard_normal((4, 4))
    covariance = root @ root.T * 1e-4
    for text in ("mean", "norm:T", "max:c", "T[2]"):
        observable = Observable.parse(text, NAMES)
        g = observable.gradient(X)
        h = 1e-6
        numeric = [(observable.value(X + h * e) - observable.value(X - h * e)) / (2 * h)
                   for e in np.eye(4)]
        np.testing.assert_allclose(g, numeric, atol=1e-8)
        assert observable.stderr(X, np.zeros(4), covariance) == pytest.approx(
            float(np.sqrt(g @ covariance @ g)))
    assert Observable.parse("mean", NAMES).stderr(X, np.full(4, 0.2)) == pytest.approx(0.1)


@pytest.mark.parametrize("text, match", [("Q", "give a variable"), ("max:Q", "starts with 'Q'"),
                                         ("9", r"index must be in \[0, 3\]")])
def test_bad_observables_are_named(text, match):
    with pytest.raises(InputError, match=match):
        Observable.parse(text, NAMES)


def test_a_models_own_observable_is_the_default():
    class Model:
        coarse_names = NAMES
        observable = "max:T"

    assert Observable.of_model(Model(), 4).label == "max T"
    assert Observable.of_model(Model(), 4, "c[1]").label == "c[1]"
    assert Observable.of_model(None, 4) is None
    assert Observable.of_model(None, 2, "x[1]").indices == (1,)
