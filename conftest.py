"""Every test of the repository (coarseframe's, the plugins', the examples') runs in its own
temporary directory: a command that writes a default output (``coarseframe fold-curve``'s
``fold-curve-MODEL-TIME.mcap``, say) must not leave it in the checkout, nor meet another
test's file from the same second."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def _in_a_temporary_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
