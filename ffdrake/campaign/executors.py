"""Where a campaign's members run: anything with `submit(fn, *args)` returning a concurrent.futures.Future.
`SerialExecutor` (this process), `process_pool` (local processes) or `dask_executor` (a Dask cluster); `wait_some`
collects the finished futures of any of them and `lost_worker_errors` names the exceptions that mean a worker was lost
(not that the call failed)."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
import sys
import time

from ffdrake.errors import CampaignError


class SerialExecutor(cf.Executor):
    """Runs each submitted call at once, in this process (for tests and debugging)."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future
            fut.set_exception(exc)
        return fut


def process_pool(workers: int | None = None) -> cf.ProcessPoolExecutor:
    """A local process pool (default: one worker per core), started with 'spawn' (no fork of a process that
    holds Drake and threads)."""
    workers = workers or os.cpu_count() or 1
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


@contextlib.contextmanager
def dask_executor(*, local_workers: int | None = None, scheduler: str | None = None):
    """An Executor over Dask: a LocalCluster of `local_workers` single-threaded worker processes, or a Client of
    the scheduler at `scheduler` (tcp://HOST:PORT; its workers must have ffdrake installed). Yields the executor
    (Client.get_executor(): concurrent.futures futures); closes the client (and the local cluster) on exit."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise CampaignError("Dask is not installed: pip install 'ffdrake[cluster]' (dask[distributed]).") from None
    if (local_workers is None) == (scheduler is None):
        raise CampaignError("dask_executor: give local_workers or scheduler (one of them).")
    cluster = None
    if local_workers is not None:
        if local_workers < 1:
            raise CampaignError(f"--dask-local {local_workers}: give at least 1 worker.")
        cluster = LocalCluster(n_workers=local_workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, ValueError) as exc:  # refused, unreachable, timed out (OSError); a malformed address
            raise CampaignError(f"could not connect to the Dask scheduler at {scheduler}: {exc}") from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def wait_some(pending: set, block: bool) -> set:
    """The done futures among `pending` (waiting for at least one if `block`); concurrent.futures futures are
    waited for, foreign ones with .done() polled."""
    if all(isinstance(f, cf.Future) for f in pending):
        done, _ = cf.wait(pending, timeout=None if block else 0, return_when=cf.FIRST_COMPLETED)
        return set(done)
    while True:
        done = {f for f in pending if f.done()}
        if done or not block:
            return done
        time.sleep(0.05)


def lost_worker_errors() -> tuple[type[BaseException], ...]:
    """The exceptions a future raises when its worker was lost rather than its call having failed: a broken pool
    (a worker died), a cancelled future and, with Dask (imported when one of its executors is in use), a killed
    worker or a closed connection to it."""
    errors: tuple[type[BaseException], ...] = (cf.BrokenExecutor, cf.CancelledError)
    if "distributed" in sys.modules:
        from distributed import KilledWorker
        from distributed.comm.core import CommClosedError
        errors += (KilledWorker, CommClosedError)
    return errors
