"""Where a sweep's chunks are flown: local processes, or a Dask cluster.

Both engines run the same :func:`fly_chunk` on the same (plan, runs) pairs
and yield ``(chunk index, rows)`` as chunks finish, with a bounded number in
flight so memory does not grow with the sweep. A run's row depends only on
the plan and its index, so the engines give identical tables.

Inside each worker the compiled batch engine runs on one thread (it would
otherwise start a thread per core in every worker process); the parallelism
is the workers'.
"""

from __future__ import annotations

import os
import signal
from collections import defaultdict
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from .. import kernels


class EngineError(Exception):
    """An engine that cannot run (missing extra, unreachable scheduler); says why."""


def local_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def fly_chunk(plan, runs, numba_threads: int = 1) -> list[dict]:
    """The rows of ``runs`` (run index, parameter columns, metrics), in the order given.

    Runs are batched by what the compiled kernel needs shared (steps, rate,
    sub-steps, recording); a batch the kernel does not cover is flown one run
    at a time, so each run takes the same engine whatever it is chunked with.
    """
    from ..sim import compiled
    from ..sim.batch import fly_metrics

    kernels.set_threads(numba_threads)
    scenarios = [plan.scenario(i) for i in runs]
    groups = defaultdict(list)
    for k, s in enumerate(scenarios):
        groups[(s.run.steps, s.run.control_rate_hz, s.run.physics_substeps, s.run.record_every)].append(k)
    metrics = [None] * len(scenarios)
    for members in groups.values():
        batch = [scenarios[k] for k in members]
        try:
            out = fly_metrics(batch, engine="compiled")
        except compiled.NotCompilable:
            out = [fly_metrics([s])[0] for s in batch]
        for k, m in zip(members, out):
            metrics[k] = m
    return [{"run": int(i), **plan.cells(int(i)), **m} for i, m in zip(runs, metrics)]


def _worker_init() -> None:
    # Ctrl-C goes to the whole process group; the parent alone decides what
    # happens (it keeps what is written and stops the workers).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def embedded(plan, chunks, workers: int):
    """Fly ``chunks`` (a list of (index, runs)) on ``workers`` local processes.

    ``workers == 1`` flies in this process, with numba on every core.
    """
    if workers <= 1:
        for k, runs in chunks:
            yield k, fly_chunk(plan, runs, numba_threads=local_cores())
        return
    import multiprocessing

    # spawn, not fork: the parent may hold numba's thread pool, which does not survive a fork
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init
    )
    finished = False
    try:
        todo = iter(chunks)
        pending = {}

        def submit():
            for k, runs in todo:
                pending[pool.submit(fly_chunk, plan, runs, 1)] = k
                return

        for _ in range(2 * workers):
            submit()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                k = pending.pop(f)
                rows = f.result()
                submit()
                yield k, rows
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # an error or an interrupt: stop the workers now, what is written stays
            processes = list(getattr(pool, "_processes", {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for p in processes:
                p.terminate()


def dask(plan, chunks, address: str):
    """Fly ``chunks`` on the Dask distributed cluster whose scheduler is at ``address``.

    The workers need this project installed (the same version): they import
    :func:`fly_chunk`. Run them one thread each (``dask worker ADDRESS
    --nthreads 1 --nworkers auto``): the batch kernel's thread count is one
    setting per process (``kernels.set_threads``), not per thread.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise EngineError("the dask engine needs the 'dask' extra: pip install 'ppc-mav[dask]'") from None
    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise EngineError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        slots = max(1, sum(client.nthreads().values()))
        shared = client.scatter(plan, broadcast=True, hash=False)
        todo = iter(chunks)
        keys = {}
        running = as_completed()

        def submit():
            for k, runs in todo:
                f = client.submit(fly_chunk, shared, list(runs), 1, pure=False)
                keys[f.key] = k
                running.add(f)
                return

        for _ in range(2 * slots):
            submit()
        for f in running:
            rows = f.result()
            k = keys.pop(f.key)
            f.release()
            submit()
            yield k, rows
    finally:
        client.close()
