"""The tubular reactor at m = 100 and m = 1000 with default options, both continuators: the
figures of issue 9's slow-subspace items, measured in one run.

    python benchmarks/tubular.py [--out DIR] [--sizes 50 500] [--continuators feedback newton]

Each run is ``coarseframe trace tubular-reactor --set points=N --continuator C --seed 1 --out
RUN.mcap --json RUN.json`` (points = N interior nodes, m = 2N). Reported per run: wall time,
accepted points, coarse steps per point (the branch's count after the start over its
points), the folds against the extended-system reference
(:data:`coarseframe_tubular.reference.FOLDS`), the CPU time of the trace's process and the
one-minute load average when it ended (wall times on a shared machine are noisy), the log's
size per coarse step and per state number of coarse-step data (m numbers per coarse step;
the start's steps, also in the log, are not counted), and how long ``coarseframe show`` and
``coarseframe replay`` take on it. An m = 1 trace (``cubic``) gives the log size the
tubular ones are compared with.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent / "coarseframe"


def _cpu() -> float:
    """CPU seconds (user + system) of the finished child processes so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed(command: list[str]) -> tuple[float, subprocess.CompletedProcess[str]]:
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    return time.perf_counter() - start, done


def _reference(points: int) -> list[float]:
    from coarseframe_tubular.reference import FOLDS, folds
    return list(FOLDS.get(points) or [da for da, _ in folds(points=points)])


def run(model: str, sets: list[str], m: int, continuator: str, out: Path,
        reference: list[float]) -> dict[str, object]:
    stem = out / f"{model}-{m}-{continuator}"
    command = [str(BIN), "trace", model, *[a for s in sets for a in ("--set", s)],
               "--continuator", continuator, "--seed", "1", "--out", f"{stem}.mcap",
               "--json", f"{stem}.json", "--force"]
    cpu = _cpu()
    seconds, done = _timed(command)
    cpu = _cpu() - cpu
    if done.returncode != 0:
        return {"model": model, "m": m, "continuator": continuator, "error": done.stderr[-400:]}
    branch = json.loads(Path(f"{stem}.json").read_text())
    points, steps = len(branch["points"]), branch["coarse_steps"]
    folds = [sp["p"] for sp in branch["special_points"] if sp["kind"] == "fold"]
    errors = [min(abs(f - r) / abs(r) for f in folds) if folds else None for r in reference]
    size = Path(f"{stem}.mcap").stat().st_size
    show, _ = _timed([str(BIN), "show", f"{stem}.mcap"])
    replay, replayed = _timed([str(BIN), "replay", f"{stem}.mcap"])
    return {"model": model, "m": m, "continuator": continuator, "seconds": round(seconds, 1),
            "cpu_seconds": round(cpu, 1), "load": [round(v, 2) for v in os.getloadavg()],
            "points": points, "rejected": branch["rejected_steps"], "coarse_steps": steps,
            "steps_per_point": round(steps / points, 1), "stop": branch["stop_reason"],
            "folds": folds, "fold_errors": errors, "log_bytes": size,
            "log_bytes_per_step": round(size / max(steps, 1)),
            "log_bytes_per_step_number": round(size / max(steps, 1) / m, 1),
            "show_seconds": round(show, 1), "replay_seconds": round(replay, 1),
            "replay_ok": replayed.returncode == 0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/tubular-bench"))
    parser.add_argument("--sizes", type=int, nargs="*", default=[50, 500],
                        help="interior nodes N (m = 2N)")
    parser.add_argument("--continuators", nargs="*", default=["feedback", "newton"])
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [run("cubic", [], 1, "feedback", args.out, [])]
    for n in args.sizes:
        for continuator in args.continuators:
            rows.append(run("tubular-reactor", [f"points={n}"], 2 * n, continuator, args.out,
                            _reference(n)))
            print(json.dumps(rows[-1]), flush=True)
    print("| model | m | continuator | wall (CPU), load | points (rejected) | coarse steps / "
          "point | stop | fold errors (relative) | log bytes / (step x m) | show | replay |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        if "error" in row:
            print(f"| {row['model']} | {row['m']} | {row['continuator']} | failed: "
                  f"{row['error'][-120:]!r} |")
            continue
        errors = ", ".join("missed" if e is None else f"{e:.1e}" for e in row["fold_errors"])
        print(f"| {row['model']} | {row['m']} | {row['continuator']} | {row['seconds']} s "
              f"({row['cpu_seconds']} s), {row['load'][0]} | "
              f"{row['points']} ({row['rejected']}) | {row['steps_per_point']} | {row['stop']} | "
              f"{errors or '-'} | {row['log_bytes_per_step_number']} | {row['show_seconds']} s "
              f"| {row['replay_seconds']} s{'' if row['replay_ok'] else ' (FAILED)'} |")
    (args.out / "rows.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
