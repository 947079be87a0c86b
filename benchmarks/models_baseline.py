"""Baseline ("before") figures for the any-dimension issue: each example model traced by the
command line with default options, both continuators, one wall-time cap per run.

    python benchmarks/models_baseline.py [--cap 300] [--only NAME ...] [--json results.json]

Every run is ``coarseframe trace MODEL [--set ...] --continuator C --seed 1 --out RUN.mcap
--json RUN.json``. Coarse steps per point: the run's own count after its start
over its accepted points when it finishes; for a killed run every coarse step in its log (the
start's included). A run that overruns the cap is killed (its process group) and its branch is
read back from the MCAP log (flushed after every point): only the branch_point,
special_point and stop records are decoded, since ``coarseframe show`` decodes every estimate
record, whose m^2 x m^2 covariance makes it take minutes at m = 100. Folds (special points of
kind ``fold``) are matched to the model's independent reference (closed form for the cubic
models, the extended-system solve for the tubular reactor): relative error in p of the
nearest found fold, or "missed".
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import attrs

BIN = Path(sys.executable).parent


def _cubic_folds(factory: Callable[[], object]) -> Callable[[], list[float]]:
    """The p of each fold of a model with a closed-form ``folds()`` [(x, p), ...]."""
    return lambda: [p for _, p in factory().folds()]


def _tubular_folds(points: int) -> Callable[[], list[float]]:
    def compute() -> list[float]:
        from coarseframe_tubular.reference import FOLDS, folds
        return list(FOLDS.get(points) or [da for da, _ in folds(points=points)])
    return compute


def _chain_folds(compartments: int) -> Callable[[], list[float]]:
    def compute() -> list[float]:
        from coarseframe_no_chain.reference import folds
        return [kr for kr, _ in folds(compartments=compartments)]
    return compute


@attrs.frozen
class Case:
    label: str
    model: str
    sets: tuple[str, ...]
    dimension: int
    reference: Callable[[], list[float]]
    probe: tuple[Callable[[object], list[float]], float]
    """A state x(model) and parameter p to time one coarse step at (near the branch)."""


def _steady_tubular(model: object) -> list[float]:
    from coarseframe_tubular.reference import steady_state
    return list(steady_state(model, 0.17))


def _steady_chain(model: object) -> list[float]:
    from coarseframe_no_chain.reference import steady_state
    return list(steady_state(model, 4.2))


def step_seconds(case: Case, repeats: int = 5) -> float:
    """Best-of-``repeats`` wall time of one coarse step (default executor, all realizations)."""
    from coarseframe import CoarseTimestepper, Registry
    params = {}
    for item in case.sets:
        name, _, value = item.partition("=")
        params[name] = int(value)
    model = Registry().create("timestepper", case.model, **params)
    state, p = case.probe
    x = state(model)
    best = float("inf")
    with CoarseTimestepper(model, seed=1) as phi:
        phi(x, p)  # compile and start workers
        for _ in range(repeats):
            started = time.perf_counter()
            phi(x, p)
            best = min(best, time.perf_counter() - started)
    return best


def cases() -> list[Case]:
    from coarseframe_cubic import CubicODE, SchloglODE
    from coarseframe_no_oxidation_ode import NoOxidationODE
    found = [
        Case("no-oxidation-ode", "no-oxidation-ode", (), 1, _cubic_folds(NoOxidationODE),
             (lambda m: [0.5], 3.96)),
        Case("cubic", "cubic", (), 1, _cubic_folds(CubicODE), (lambda m: [0.0], 0.0)),
        Case("schlogl-ode", "schlogl-ode", (), 1, _cubic_folds(SchloglODE),
             (lambda m: [247.6], 200.0)),
        Case("schlogl-ssa", "schlogl-ssa", (), 1, _cubic_folds(SchloglODE),
             (lambda m: [247.6], 200.0)),
        Case("tubular m=100", "tubular-reactor", (), 100, _tubular_folds(50),
             (_steady_tubular, 0.17)),
        Case("tubular m=1000", "tubular-reactor", ("points=500",), 1000, _tubular_folds(500),
             (_steady_tubular, 0.17)),
    ]
    try:
        import coarseframe_no_chain  # noqa: F401
    except ImportError:
        return found
    found += [Case("no-chain-ode m=16", "no-chain-ode", (), 16, _chain_folds(16),
                   (_steady_chain, 4.2)),
              Case("no-chain-ssa m=16", "no-chain-ssa", (), 16, _chain_folds(16),
                   (_steady_chain, 4.2))]
    return found


def _limit_memory(gigabytes: float) -> Callable[[], None]:
    """preexec_fn: cap the run's address space, so a run that tries to build an m^2 x m^2
    covariance fails with MemoryError instead of taking the shared machine down."""
    limit = int(gigabytes * 2**30)
    return lambda: resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def read_log(path: Path) -> dict:
    """Accepted points, folds and stop reason of a (possibly killed) run's log: one pass of
    MCAP's stream reader, decoding only the branch_point, special_point and stop messages."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    points, special, stop, coarse_steps = [], [], None, 0
    topics: dict[int, str] = {}
    try:
        with open(path, "rb") as stream:
            for record in StreamReader(stream, record_size_limit=None).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                    continue
                if not isinstance(record, Message):
                    continue
                topic = topics.get(record.channel_id)
                if topic == "coarse_step":
                    coarse_steps += 1
                elif topic in ("branch_point", "special_point", "stop"):
                    data = json.loads(record.data)
                    if topic == "branch_point" and data.get("accepted"):
                        points.append({"p": data["point"]["p"]})
                    elif topic == "special_point":
                        special.append({"kind": data["kind"], "p": data["p"]})
                    elif topic == "stop":
                        stop = data.get("reason")
    except Exception as exc:  # the kill cut the file inside a record: keep what was read
        stop = stop or f"log cut ({type(exc).__name__})"
    return {"points": points, "special_points": special, "stop_reason": stop,
            "coarse_steps": coarse_steps}


def run(case: Case, continuator: str, cap: float, workdir: Path, memory_gb: float) -> dict:
    stem = workdir / f"{case.model}-{len(case.sets)}-{continuator}"
    log, out = stem.with_suffix(".mcap"), stem.with_suffix(".json")
    command = [str(BIN / "coarseframe"), "trace", case.model]
    for item in case.sets:
        command += ["--set", item]
    command += ["--continuator", continuator, "--seed", "1", "--out", str(log),
                "--json", str(out)]
    started = time.perf_counter()
    with open(stem.with_suffix(".stderr"), "w") as stderr:
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr,
                                   start_new_session=True,
                                   preexec_fn=_limit_memory(memory_gb))
        try:
            status = process.wait(timeout=cap)
            killed = False
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            status, killed = None, True
    seconds = time.perf_counter() - started
    branch = None
    if out.exists():
        branch = json.loads(out.read_text())
    elif log.exists():
        branch = read_log(log)
    last_error = stem.with_suffix(".stderr").read_text().strip().splitlines()
    result = {"model": case.label, "m": case.dimension, "continuator": continuator,
              "seconds": round(seconds, 1), "exit_status": status, "killed": killed,
              "command": " ".join(command[1:]).replace(str(workdir) + "/", "/tmp/")}
    if branch is None:
        result.update(points=0, steps_per_point=None, stop="no log: " + (
            last_error[-1][:160] if last_error else "?"), folds=[])
        return result
    points = branch.get("points", [])
    steps = branch.get("coarse_steps") or sum(p.get("coarse_steps", 0) for p in points)
    reason = branch.get("stop_reason")
    stop = "killed at cap" if killed else (str(reason) if reason else "crashed")
    if status not in (0, None) and last_error:
        stop += f" ({last_error[-1][:160]})"
    result.update(points=len(points), coarse_steps=steps,
                  steps_per_point=round(steps / len(points), 1) if points else None,
                  stop=stop, folds=[sp["p"] for sp in branch.get("special_points", [])
                                    if sp["kind"] == "fold"])
    return result


def compare(found: list[float], reference: list[float]) -> str:
    parts = []
    for exact in reference:
        if not found:
            parts.append(f"{exact:.6g}: missed")
            continue
        nearest = min(found, key=lambda p: abs(p - exact))
        error = abs(nearest - exact) / abs(exact)
        parts.append(f"{exact:.6g}: missed" if error > 0.05 else f"{exact:.6g}: {error:.1e}")
    return f"{len(found)} found; " + ", ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cap", type=float, default=300.0, help="seconds per run")
    parser.add_argument("--only", nargs="*", default=None, help="labels or model names")
    parser.add_argument("--memory-gb", type=float, default=10.0,
                        help="address-space cap per run (GiB)")
    parser.add_argument("--keep", default=None, help="keep logs and stderr in this directory")
    parser.add_argument("--continuators", nargs="*", default=["feedback", "newton"])
    parser.add_argument("--json", default=None, help="write the rows here")
    args = parser.parse_args()
    workdir = Path(args.keep or tempfile.mkdtemp(prefix="models-baseline-"))
    workdir.mkdir(parents=True, exist_ok=True)
    selected = [case for case in cases()
                if not args.only or case.label in args.only or case.model in args.only]
    print("| model | m | one coarse step (best of 5, default executor) |")
    print("|---|---|---|")
    for case in selected:
        print(f"| {case.label} | {case.dimension} | {1e3 * step_seconds(case):.2f} ms |",
              flush=True)
    print()
    rows = []
    print("| model | m | continuator | points | coarse steps/point | stop | folds vs reference "
          "(relative error) | wall time |")
    print("|---|---|---|---|---|---|---|---|")
    for case in selected:
        reference = case.reference()
        for continuator in args.continuators:
            row = run(case, continuator, args.cap, workdir, args.memory_gb)
            row["reference_folds"] = reference
            row["fold_errors"] = compare(row["folds"], reference)
            rows.append(row)
            per_point = (row["steps_per_point"] if row["steps_per_point"] is not None
                         else f"- ({row.get('coarse_steps', 0)} steps, no point)")
            print(f"| {row['model']} | {row['m']} | {continuator} | {row['points']} | "
                  f"{per_point} | {row['stop']} | {row['fold_errors']} | "
                  f"{row['seconds']} s |", flush=True)
    print("\ncommands (run from the repository, venv active):")
    for row in rows:
        print("  coarseframe " + row["command"])
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    if not args.keep:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
