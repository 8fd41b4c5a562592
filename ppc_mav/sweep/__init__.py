"""Monte Carlo and grid sweeps over a scenario: ``ppc-mav sweep SWEEP.toml --out DIR``.

A sweep file (``docs/sweeps.md``) names a base scenario, fixed overrides and
parameters drawn from distributions or grids. :func:`run_sweep` flies every
run of it in chunks (:mod:`.engines`), writes one row per run to
``DIR/runs.csv`` or ``DIR/runs.parquet`` as chunks finish (:mod:`.store`),
and ends with ``DIR/summary.json``, figures and a printed summary
(:mod:`.summary`). Run again with the same ``DIR``, it flies only the runs
that are missing; ``DIR/sweep.json`` records the sweep's digest, so a changed
sweep file or base scenario is refused rather than mixed in.

Rows are written in run order as chunks come back (a few chunks wait at
most), so memory stays flat with the number of runs.
"""

from __future__ import annotations

import json
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.loader import ConfigError
from .engines import EngineError, local_cores
from .spec import Plan, auto_chunk, load_sweep
from .store import STORES, StoreError

__all__ = ["EngineError", "Plan", "StoreError", "SweepResult", "load_sweep", "read_rows", "run_sweep"]

ENGINES = ("embedded", "dask")


@dataclass(frozen=True)
class SweepResult:
    """What one invocation did: the summary (as in summary.json) and the runs it flew."""

    summary: dict
    flown: int
    done_before: int
    out: Path
    figures: tuple[Path, ...]


def _chunks(done: np.ndarray, chunk: int):
    """(index, runs) of the runs not done, by the fixed blocks [k chunk, (k + 1) chunk), lazily."""
    for k in range(-(-done.size // chunk)):
        runs = np.flatnonzero(~done[k * chunk : (k + 1) * chunk])
        if runs.size:
            yield k, [int(i) + k * chunk for i in runs]


def _count_chunks(done: np.ndarray, chunk: int) -> int:
    pad = np.ones(-(-done.size // chunk) * chunk, dtype=bool)
    pad[: done.size] = done
    return int((~pad.reshape(-1, chunk)).any(axis=1).sum())


def _prepare(out: Path, plan: Plan, fmt: str | None, workers: int) -> dict:
    """Create or check DIR/sweep.json; returns it (with the format and chunk to use)."""
    meta_path = out / "sweep.json"
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{meta_path}: unreadable ({exc}); move the folder away to start over") from None
        if meta.get("digest") != plan.digest:
            raise ConfigError(
                f"{out}: holds runs of a different sweep (the sweep file or its base scenario "
                f"changed since {meta_path} was written); use another --out or delete {out}"
            )
        if fmt is not None and fmt != meta["format"]:
            raise ConfigError(
                f"{out}: holds a {meta['format']} table; run with --format {meta['format']} or use another --out"
            )
        return meta
    for name in ("runs.csv", "runs.parquet", "runs.parts"):
        if (out / name).exists():
            raise ConfigError(f"{out}: holds {name} but no sweep.json; move them away or use another --out")
    meta = {
        "sweep": plan.name,
        "sweep_file": plan.source,
        "base": plan.base_source,
        "digest": plan.digest,
        "format": fmt or "csv",
        "runs": plan.total,
        "samples": plan.samples,
        "grid_points": plan.grid_size,
        "seed": plan.seed,
        "chunk": plan.chunk or auto_chunk(plan, workers),
        "column_types": plan.column_types(),
        "run_order": "run = sample * grid_points + grid index (last grid parameter fastest)",
        "params": [
            {
                "key": p.key,
                "name": p.name,
                "op": p.op,
                "kind": p.kind,
                "columns": list(p.columns),
                "args": [np.asarray(a).tolist() if isinstance(a, np.ndarray) else a for a in p.args],
            }
            for p in plan.params
        ],
        "definition": plan.definition,
    }
    out.mkdir(parents=True, exist_ok=True)
    tmp = meta_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    tmp.replace(meta_path)
    return meta


def open_store(out: Path, plan: Plan, fmt: str):
    return STORES[fmt](out, plan.column_types())


def read_rows(out: str | Path, columns=None):
    """The rows of the sweep in ``out`` as dicts of typed values, in run order, streamed."""
    out = Path(out)
    meta = json.loads((out / "sweep.json").read_text())
    return STORES[meta["format"]](out, meta["column_types"]).rows(columns)


def run_sweep(
    path,
    out,
    *,
    engine: str = "embedded",
    scheduler: str | None = None,
    workers: int | None = None,
    fmt: str | None = None,
    progress: bool = True,
    figures: bool = True,
    log=None,
) -> SweepResult:
    """Fly the runs of the sweep file ``path`` missing from ``out``, then summarise all of them.

    ``engine``: "embedded" (``workers`` local processes, default one per
    core; 1 flies in this process) or "dask" (the cluster at ``scheduler``).
    ``fmt``: "csv" (default for a new folder) or "parquet"; a resumed folder
    keeps its format. Raises ConfigError for a bad sweep file or a folder
    holding another sweep, EngineError when the engine cannot start.
    """
    from tqdm import tqdm

    from . import engines
    from .summary import summarise, write_figures

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "dask" and not scheduler:
        raise EngineError("--engine dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
    if workers is not None and workers < 1:
        raise EngineError(f"--workers must be >= 1, got {workers}")
    workers = workers or local_cores()
    plan = load_sweep(path)
    out = Path(out)
    meta = _prepare(out, plan, fmt, workers)
    store = open_store(out, plan, meta["format"])
    done = store.done(plan.total)
    done_before = int(done.sum())
    chunk = int(meta["chunk"])
    n_chunks = _count_chunks(done, chunk)
    issued = deque()  # chunk indices handed to the engine, in the order their rows are written

    def feed():
        for k, runs in _chunks(done, chunk):
            issued.append(k)
            yield k, runs

    if engine == "dask":
        source = engines.dask(plan, feed(), scheduler) if n_chunks else iter(())
        label, nworkers = f"dask at {scheduler}", None
    else:
        nworkers = min(workers, max(1, n_chunks))
        source = engines.embedded(plan, feed(), nworkers) if n_chunks else iter(())
        label = "embedded"

    t0 = time.perf_counter()
    flown = 0
    waiting = {}
    with tqdm(
        total=plan.total,
        initial=done_before,
        unit="run",
        desc=plan.name,
        disable=not progress,
        file=sys.stderr,
        mininterval=0.5,
        smoothing=0.1,
    ) as bar:
        try:
            for k, rows in source:
                waiting[k] = rows
                while issued and issued[0] in waiting:
                    rows = sorted(waiting.pop(issued.popleft()), key=lambda r: r["run"])
                    store.append(rows)
                    flown += len(rows)
                    bar.update(len(rows))
        finally:
            close = getattr(source, "close", None)
            if close is not None:
                close()
    wall = time.perf_counter() - t0
    store.finish()

    summary = summarise(store, plan)
    summary.update(
        flown_now=flown,
        engine=label,
        workers=nworkers,
        wall_s=wall,
        runs_per_s=flown / wall if wall > 0 and flown else None,
        table=str(store.path.name),
        format=meta["format"],
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n")
    written = tuple(write_figures(summary, plan, store, out)) if figures else ()
    return SweepResult(summary=summary, flown=flown, done_before=done_before, out=out, figures=written)
