"""``ppc-mav analyze FLIGHT.ulg``: metrics.json, timeseries.npz and the figures from an onboard log.

The same outputs as for a ``.tlog`` (``ppc_mav.cli``), from every control
step (:mod:`.from_ulog`); ``--csv`` / ``--parquet`` also write every topic of
the log as a table for pandas.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def run(args) -> int:
    from .figures import flight_input_units, write_figures
    from .from_ulog import UlogReadError, export_table, read_ulog
    from .metrics import compute_metrics, summary_table
    from .timeseries import save_timeseries

    out = Path(args.out)
    try:
        ts, info = read_ulog(args.log)
        tables = []
        for fmt in ("csv", "parquet"):
            if getattr(args, fmt, False):
                tables += export_table(args.log, out / "tables", fmt)
    except UlogReadError as exc:
        print(f"ppc-mav analyze: {exc}", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    window = info.first_active_s + args.transient
    if window >= info.last_s:
        window = info.first_active_s + 0.5 * (info.last_s - info.first_active_s)
        print(
            f"note: the flight is shorter than the {args.transient:g} s transient; "
            f"steady-state metrics from t = {window:.3f} s",
            file=sys.stderr,
        )
    metrics = compute_metrics(ts, transient_s=window)
    metrics.update(
        {
            "log": str(args.log),
            "samples": info.samples,
            "first_active_s": info.first_active_s,
            "dropouts": info.dropouts,
            "file_corruption": info.corrupt,
            "transient_after_arming_s": args.transient,
        }
    )
    if info.corrupt:
        print(
            "note: the log is cut or damaged (a vehicle killed mid-write?); read up to the last whole message",
            file=sys.stderr,
        )
    save_timeseries(out / "timeseries.npz", ts)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    figures = (
        []
        if args.no_figures
        else write_figures(
            ts, out, title=Path(args.log).stem, input_unit=flight_input_units(ts.n_axes), steady_from_s=window
        )
    )
    print(summary_table(metrics))
    extra = f", {len(tables)} tables in {out / 'tables'}/" if tables else ""
    print(f"wrote {out / 'metrics.json'}, {out / 'timeseries.npz'} and {len(figures)} figures in {out}/{extra}")
    return 0
