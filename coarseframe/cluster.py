"""A Dask cluster as the executor of coarse steps: one the run starts, or one it connects to.

:class:`DaskCluster` wraps a ``distributed.Client`` as a :class:`concurrent.futures.Executor`
that also says how many worker threads the cluster has now (:meth:`DaskCluster.threads`),
which is what the coarse timestepper splits each call's realizations by. Tasks are submitted
impure (``pure=False``), so a call is never served from a cached result of an identical
earlier one, and without Dask's ``retries``: Dask reruns a task whose worker died (up to its
``distributed.scheduler.allowed-failures``), which cannot change a result since realization
``i`` always draws the same random numbers, but an exception raised by the simulator is
reported, not retried. A task lost that way, or cancelled by the scheduler, fails with
:class:`WorkerLost`.

``distributed`` is optional (the ``dask`` extra); it is imported only when a cluster is used.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import BrokenExecutor, Executor, Future
from typing import TYPE_CHECKING, Any

from coarseframe.errors import InputError, SimulatorError

if TYPE_CHECKING:
    import distributed

THROUGHPUT = {"distributed.worker.profile.enabled": False}
"""Dask settings of the LocalCluster a run starts (its nannies keep them for the workers they
restart). Each worker's statistical profiler samples every thread's stack every 10 ms: CPU
taken from the simulation when the workers fill the cores, as they do here."""


class _Quiet:
    """The ``distributed`` logger held at ERROR while any LocalCluster of ours is open (each
    LocalCluster's own ``silence_logs`` restores the level when it closes, even while another
    is still open), and given back its level when the last one closes."""

    def __init__(self) -> None:
        self.open = 0
        self.level = logging.NOTSET

    def enter(self) -> None:
        logger = logging.getLogger("distributed")
        if not self.open:
            self.level = logger.level
        self.open += 1
        logger.setLevel(logging.ERROR)

    def leave(self) -> None:
        self.open -= 1
        logging.getLogger("distributed").setLevel(self.level if not self.open
                                                  else logging.ERROR)


_quiet = _Quiet()


@contextlib.contextmanager
def _interrupts_ignored() -> Iterator[None]:
    """SIGINT ignored within the block, in the main thread (elsewhere it cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class WorkerLost(BrokenExecutor):
    """A task's worker died more often than Dask allows, or the scheduler dropped the task."""


def check_installed(what: str) -> None:
    """An InputError naming ``what`` unless ``distributed`` can be imported."""
    if importlib.util.find_spec("distributed") is None:
        raise InputError(f"{what} needs Dask's distributed package, which is not installed "
                         "(pip install 'coarseframe[dask]')")


def _connect_timeout() -> float:
    """Seconds to wait for a scheduler: Dask's ``distributed.comm.timeouts.connect`` (30 s
    unless configured, e.g. ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s``)."""
    import dask
    from dask.utils import parse_timedelta

    return float(parse_timedelta(dask.config.get("distributed.comm.timeouts.connect")))


class DaskCluster(Executor):
    """A ``distributed.Client`` as an executor, closed with it if this object opened it.

    Build one with :meth:`start` (a ``LocalCluster`` on this machine), :meth:`connect` (a
    running scheduler, e.g. one started by dask-jobqueue) or :meth:`attach` (a client the
    caller made and keeps).
    """

    def __init__(self, client: distributed.Client, description: str, *,
                 owned: bool) -> None:
        self.client = client
        self.description = description
        """What the cluster is, for messages ("a LocalCluster of 2 workers")."""
        self.owned = owned
        """Whether :meth:`shutdown` closes the client (and the cluster it started)."""

    @classmethod
    def start(cls, workers: int) -> DaskCluster:
        """A quiet ``LocalCluster`` of ``workers`` single-threaded worker processes (no
        dashboard; closed with this object). Processes, because a plugin's Python code holds
        the GIL; one thread each, so that the cluster's threads are the machine's cores.
        While any is open, the scheduler and nannies it runs in this process log errors only
        (their INFO lines on starting and closing are not the run's business).

        The workers ignore SIGINT: a terminal's Ctrl-C goes to the whole process group, and
        this process, which closes the cluster, should be the only one to react (no worker
        tracebacks). They inherit that from this process, which ignores SIGINT while they
        are spawned (a worker a nanny restarts later does not)."""
        check_installed("executor = 'dask'")
        import dask
        import distributed

        _quiet.enter()
        try:
            with dask.config.set(THROUGHPUT), _interrupts_ignored():
                cluster = distributed.LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True,
                    dashboard_address=None, silence_logs=logging.ERROR,
                    scheduler_kwargs={"dashboard_address": ":0"})  # no warning if 8787 is taken
            client = distributed.Client(cluster, set_as_default=False)
        except BaseException:
            _quiet.leave()
            raise
        return cls(client, f"a LocalCluster of {workers} worker(s)", owned=True)

    @classmethod
    def connect(cls, address: str) -> DaskCluster:
        """A client of the scheduler at ``address``; an InputError if none answers in time."""
        check_installed(f"scheduler = {address!r}")
        import distributed

        timeout = _connect_timeout()
        try:
            client = distributed.Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(f"scheduler = {address!r}: could not connect to a Dask "
                             f"scheduler within {timeout:g} s ({reason})") from None
        return cls(client, f"the Dask cluster at {address}", owned=True)

    @classmethod
    def attach(cls, client: distributed.Client) -> DaskCluster:
        """The caller's client, left open by :meth:`shutdown`."""
        return cls(client, f"the Dask cluster of {client!r}", owned=False)

    def threads(self, timeout: float | None = None) -> int:
        """Worker threads in the cluster now. A cluster without workers (an adaptive one
        scaled to nothing, jobs still queued) is waited for until one joins, so that the
        step is split by a real count; a SimulatorError if none does within ``timeout``."""
        threads = sum(self.client.nthreads().values())
        if threads:
            return threads
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise SimulatorError(f"no worker joined {self.description} within the timeout "
                                 f"of {timeout:g} s") from None
        return sum(self.client.nthreads().values())

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        task = self.client.submit(fn, *args, pure=False, **kwargs)
        future: Future = Future()

        def cancel_task(future: Future) -> None:
            if future.cancelled():
                task.cancel()

        def settle(task: distributed.Future) -> None:
            if not future.set_running_or_notify_cancel():
                return  # cancelled here: the task was cancelled with it
            if task.status == "cancelled":
                future.set_exception(WorkerLost(f"{self.description} cancelled the task "
                                                "(its scheduler or workers went away)"))
                return
            try:
                outcome = task.result() if task.status == "finished" else task.exception()
            except Exception as exc:  # the result was lost on its way here
                outcome = WorkerLost(f"the task's result was lost on {self.description} "
                                     f"({type(exc).__name__}: {exc})")
            if type(outcome).__name__ == "KilledWorker":
                outcome = WorkerLost(f"Dask gave up on the task after its worker died "
                                     f"repeatedly on {self.description}")
            if isinstance(outcome, BaseException):
                future.set_exception(outcome)
            else:
                future.set_result(outcome)

        future.add_done_callback(cancel_task)
        task.add_done_callback(settle)
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Close the client (and the LocalCluster it started) if this object opened it."""
        if self.owned:
            self.owned = False
            cluster = self.client.cluster
            self.client.close()
            if cluster is not None:
                cluster.close()
                _quiet.leave()

