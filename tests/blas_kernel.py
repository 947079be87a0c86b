"""Tests that recompute a stored log's numbers run under the BLAS kernels it was written with.

A replay redoes every estimate, design and solve of a logged trace and asks that each coarse
step be requested exactly as recorded. OpenBLAS picks its kernels by CPU, and kernels round
differently; the solves at a fold amplify that (the stored logs, written under OpenBLAS's
SkylakeX kernels, replayed under its Haswell ones on an AMD EPYC: p off in its last bit after
90 coarse steps, by 2e-7 relative after 328). A test marked ``written_kernel`` therefore runs
in a child process told to use the log's kernels (``OPENBLAS_CORETYPE``) where this process
uses others, and is skipped, saying why, on a CPU that cannot run them.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

WRITTEN_WITH = "SkylakeX"
"""The OpenBLAS kernels the stored logs in tests/data were written with (Intel AVX-512)."""

NEEDS = {"SkylakeX": ("avx512f", "avx512dq", "avx512bw", "avx512vl", "avx512cd")}
"""The CPU flags each kernel set executes."""

CHILD = "COARSEFRAME_TEST_KERNEL"
"""Set in the child, which runs the test itself whatever its kernels turn out to be."""


def openblas_kernels() -> set[str]:
    """The kernels the loaded OpenBLAS libraries (numpy's and scipy's) use."""
    from coarseframe.run import blas_libraries

    return {kernels for library, _, kernels in blas_libraries() if library == "openblas"}


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    return {flag for line in text.splitlines() if line.startswith("flags")
            for flag in line.split(":", 1)[1].split()}


def run_in_written_kernel(item: pytest.Function) -> bool:
    """Run ``item`` in a child under :data:`WRITTEN_WITH` when this process's kernels
    differ; True if it was run there (passed), False if it should run here."""
    if os.environ.get(CHILD) or openblas_kernels() == {WRITTEN_WITH}:
        return False
    missing = [flag for flag in NEEDS[WRITTEN_WITH] if flag not in _cpu_flags()]
    if missing:
        pytest.skip(f"the stored log was written under OpenBLAS's {WRITTEN_WITH} kernels, "
                    f"which this CPU cannot run (no {', '.join(missing)}); this machine's "
                    f"kernels {sorted(openblas_kernels())} round differently")
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "OPENBLAS_CORETYPE": WRITTEN_WITH, CHILD: "1"}
    child = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "",
         "--rootdir", str(root), item.nodeid],
        cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert child.returncode == 0, (
        f"under OPENBLAS_CORETYPE={WRITTEN_WITH}:\n{child.stdout[-4000:]}{child.stderr[-2000:]}")
    return True
