"""Dask clusters: a trace through --scheduler equals the serial one, the split follows the
cluster's threads, worker deaths are retried, mistakes are one-line errors."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import attrs
import pytest

from coarseframe import CoarseTimestepper, InputError, SimulatorError
from coarseframe.cli import main
from coarseframe.coarse import LONGEST_TASK, SHORTEST_TASK, block_count
from coarseframe.log import read_log
from test_coarse import NoisyShift
from test_log_cli import cut

distributed = pytest.importorskip("distributed")
dask = pytest.importorskip("dask")

TRACE = ["trace", "no-oxidation-kmc", "--set", "sites=20000", "--set", "realizations=20",
         "--seed", "1", "--option", "max_points=4", "--quiet"]


@pytest.fixture
def cluster():
    """An in-process LocalCluster (threads: starts in a fraction of a second)."""
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None,
                                  scheduler_kwargs={"dashboard_address": ":0"}) as local:
        yield local


EVOLVED: list[float] = []
"""The states evolve() was called with, by the workers of this process's clusters."""


@attrs.frozen
class Sleepy(NoisyShift):
    """NoisyShift's x -> x + p + N(0, 1), ``seconds`` of wall time per realization;
    realization ``fail_at`` raises, and ``die_once`` (a file path) kills its worker process
    the first time (the file says it happened)."""

    seconds: float = 0.0
    fail_at: float | None = None
    die_once: str | None = None
    realizations = 12

    def evolve(self, state, p, horizon, rng):
        EVOLVED.append(state[0])
        time.sleep(self.seconds)
        if self.fail_at is not None and state[0] == self.fail_at:
            raise ValueError("the simulator gave up")
        if self.die_once is not None and not os.path.exists(self.die_once):
            Path(self.die_once).touch()
            os._exit(1)
        return super().evolve(state, p, horizon, rng)


@pytest.mark.parametrize(("threads", "seconds", "count"), [
    (4, None, 4),                      # nothing measured yet: one task per thread
    (100, None, 12),                   # never more tasks than realizations
    (4, 4 * SHORTEST_TASK, 4),
    (8, 3.5 * SHORTEST_TASK, 3),       # cheap: fewer tasks than threads, none too short
    (8, 0.1 * SHORTEST_TASK, 1),
    (2, 2 * LONGEST_TASK, 2),
    (2, 5 * LONGEST_TASK, 6),          # long: whole tasks per thread, none too long
])
def test_block_count(threads, seconds, count):
    assert block_count(12, threads, seconds) == count


def test_a_trace_through_a_scheduler_is_the_serial_trace(cluster, tmp_path, capsys):
    cluster.scale(2)
    paths = {}
    for how in (["--executor", "serial"], ["--scheduler", cluster.scheduler_address]):
        paths[how[0]] = tmp_path / f"{how[0][2:]}.json"
        assert main([*TRACE, *how, "--out", str(tmp_path / f"{how[0][2:]}.mcap"),
                     "--json", str(paths[how[0]])]) == 0
    assert json.loads(paths["--scheduler"].read_text()) == \
        json.loads(paths["--executor"].read_text())
    log = tmp_path / "scheduler.mcap"
    assert read_log(log).records("config")[0].executor == "dask"  # the address is not kept
    assert main(["replay", str(log)]) == 0
    assert "every record identical" in capsys.readouterr().out
    half, whole = cut(log, tmp_path / "half.mcap", 0.5), tmp_path / "resumed.mcap"
    for how in (["--scheduler", cluster.scheduler_address], ["--executor", "serial"]):
        assert main(["resume", str(half), *how, "--out", str(whole), "--force"]) == 0
        assert read_log(whole).records("stop")[-1].branch == \
            read_log(log).records("stop")[-1].branch


def test_the_split_follows_the_cluster_and_never_changes_a_result(cluster):
    model = Sleepy(seconds=0.02)  # 0.24 s a call: one task per thread for up to 4 threads
    with CoarseTimestepper(model, seed=3, executor="serial") as serial:
        reference = [serial([0.0, 0.0], 0.1) for _ in range(3)]
    with CoarseTimestepper(model, seed=3, scheduler=cluster.scheduler_address) as phi:
        steps, blocks = [phi([0.0, 0.0], 0.1)], [phi.blocks]
        for workers in (3, 2):  # the cluster grows, then shrinks, while the run goes on
            cluster.scale(workers)
            while len(cluster.scheduler.workers) != workers:
                time.sleep(0.02)
            steps.append(phi([0.0, 0.0], 0.1))
            blocks.append(phi.blocks)
    assert blocks == [1, 3, 2]
    assert steps == reference


def test_step_says_how_many_tasks_it_sent(cluster, capsys):
    cluster.scale(2)
    cluster.wait_for_workers(2)
    assert main(["step", "no-oxidation-kmc", "--x", "0.4", "--set", "sites=2000", "--set",
                 "realizations=10", "--scheduler", cluster.scheduler_address, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tasks"] == 2  # one per thread at first


def test_a_simulator_exception_is_reported_once_not_retried(cluster):
    with CoarseTimestepper(Sleepy(fail_at=1), scheduler=cluster.scheduler_address) as phi:
        EVOLVED.clear()
        with pytest.raises(SimulatorError, match=r"evolve\(\) \(given a ndarray\) failed in "
                                                 r"realization 0 at x=\[1.0, 1.0\], p=0.5: "
                                                 "ValueError: the simulator gave up"):
            phi([1.0, 1.0], 0.5)
        assert EVOLVED == [1.0]  # one task, stopped at its first realization, run once
        assert phi([0.0, 0.0], 0.5).realizations == 12  # the cluster takes the next call


def test_a_timeout_cancels_the_tasks_on_the_cluster(cluster):
    with CoarseTimestepper(Sleepy(seconds=0.1), scheduler=cluster.scheduler_address,
                           timeout=0.3) as phi:
        with pytest.raises(SimulatorError, match="within the timeout of 0.3 s .* were cancelled"):
            phi([0.0, 0.0], 0.0)


def test_a_killed_worker_is_retried_without_changing_the_result(tmp_path):
    """executor='dask': the LocalCluster the timestepper starts (worker processes) and closes;
    the worker that dies is restarted by its nanny and its task rerun."""
    with CoarseTimestepper(Sleepy(), seed=5, executor="serial") as serial:
        reference = serial([0.0, 0.0], 0.2)
    model = Sleepy(die_once=str(tmp_path / "died"))
    with CoarseTimestepper(model, seed=5, executor="dask", workers=1) as phi:
        assert phi([0.0, 0.0], 0.2) == reference
        client = phi._pool.client
    assert (tmp_path / "died").exists()
    assert client.status == "closed"


def test_an_unreachable_scheduler_is_an_input_error_after_the_connect_timeout(capsys):
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        with CoarseTimestepper(Sleepy(), scheduler="tcp://127.0.0.1:9") as phi:
            with pytest.raises(InputError, match=r"scheduler = 'tcp://127.0.0.1:9': could not "
                                                 r"connect to a Dask scheduler within 1 s"):
                phi([0.0, 0.0], 0.0)
        assert main(["step", "no-oxidation-kmc", "--x", "0.4", "--set", "sites=100",
                     "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "could not connect" in err


@pytest.mark.parametrize(("args", "message"), [
    (["--scheduler", "tcp://127.0.0.1:9", "--executor", "serial"],
     "--scheduler runs the realizations on a Dask cluster; it cannot be combined with "
     "--executor serial"),
    (["--executor", "dask"], "executor = 'dask' needs Dask's distributed package, which is not "
                             "installed (pip install 'coarseframe[dask]')"),
])
def test_executor_mistakes_are_one_line_errors(monkeypatch, capsys, args, message):
    monkeypatch.setitem(__import__("sys").modules, "distributed", None)  # as if not installed
    assert main(["step", "no-oxidation-kmc", "--x", "0.4", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_the_api_refuses_a_scheduler_with_another_executor():
    with pytest.raises(InputError, match="contradicts executor = 'threads'"):
        CoarseTimestepper(Sleepy(), executor="threads", scheduler="tcp://127.0.0.1:9")
