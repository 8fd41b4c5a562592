"""What a finished sweep says: held fraction, margins, worst run, and figures.

Computed by streaming the table twice with only the columns it needs: the
first pass counts, keeps the margins (8 bytes a run, for exact quantiles)
and the worst run, and finds each parameter column's range; the second bins
every parameter column and counts the runs that held the bounds per bin.

Bins: a parameter drawn from ``choice`` or ``grid`` has one bin per listed
value; a ``uniform``/``normal`` one has :data:`BINS` equal bins over the
values seen (``loguniform``: equal in log). The held fraction in each bin
comes with a 95 % Wilson score interval.
"""

from __future__ import annotations

import math
import re
from array import array
from itertools import pairwise
from pathlib import Path

import numpy as np

BINS = 10


def wilson(held: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``held / n``."""
    if n == 0:
        return (0.0, 1.0)
    p = held / n
    d = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, centre - half), min(1.0, centre + half))


def _categories(p) -> list[list]:
    """Per column of parameter ``p`` (choice/grid), its distinct values in listed order."""
    out = [[] for _ in p.columns]
    for v in p.args:
        for j, x in enumerate(p.cells(v).values()):
            if x not in out[j]:
                out[j].append(x)
    return out


def summarise(store, plan) -> dict:
    """The sweep's summary (JSON-ready) from its stored rows."""
    params = plan.params
    cols = ["run", "funnel_held", "min_funnel_margin", "first_violation_s", "diverged_at_s", *plan.param_columns]
    margins = array("d")
    n = held = diverged = 0
    worst = None
    lo = {c: math.inf for c in plan.param_columns}
    hi = {c: -math.inf for c in plan.param_columns}
    for row in store.rows(cols):
        n += 1
        gone = row["diverged_at_s"] is not None  # a diverged run never holds, whatever its row says
        held += bool(row["funnel_held"]) and not gone
        diverged += gone
        m = row["min_funnel_margin"]
        if m is not None and not gone:  # a diverged run's margin is that of its recorded part only
            margins.append(m)
        rank = -math.inf if (m is None or gone) else m
        if worst is None or rank < worst[0]:
            worst = (rank, row)
        for c in plan.param_columns:
            v = row[c]
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                lo[c], hi[c] = min(lo[c], v), max(hi[c], v)

    tables = {}
    edges = {}
    for p in params:
        cats = _categories(p) if p.kind in ("choice", "grid") else None
        for j, c in enumerate(p.columns):
            if cats is not None:
                tables[c] = {"values": cats[j], "runs": [0] * len(cats[j]), "held": [0] * len(cats[j])}
            elif lo[c] <= hi[c]:
                if p.kind == "loguniform" and lo[c] > 0:
                    e = np.geomspace(lo[c], hi[c] if hi[c] > lo[c] else lo[c] * 1.001, BINS + 1)
                else:
                    e = np.linspace(lo[c], hi[c] if hi[c] > lo[c] else lo[c] + 1e-12, BINS + 1)
                edges[c] = e
                tables[c] = {
                    "bins": [[float(a), float(b)] for a, b in pairwise(e)],
                    "runs": [0] * BINS,
                    "held": [0] * BINS,
                }
    if tables:
        for row in store.rows(["funnel_held", "diverged_at_s", *tables]):
            ok = bool(row["funnel_held"]) and row["diverged_at_s"] is None
            for c, t in tables.items():
                v = row[c]
                if c in edges:
                    k = int(np.clip(np.searchsorted(edges[c], v, side="right") - 1, 0, BINS - 1))
                else:
                    k = t["values"].index(v)
                t["runs"][k] += 1
                t["held"][k] += ok
        for t in tables.values():
            t["held_fraction"] = [h / r if r else None for h, r in zip(t["held"], t["runs"])]
            t["held_fraction_95ci"] = [list(wilson(h, r)) if r else None for h, r in zip(t["held"], t["runs"])]

    ms = np.frombuffer(margins, dtype=float) if len(margins) else np.zeros(0)
    quant = {
        k: (float(np.quantile(ms, q)) if ms.size else None)
        for k, q in (("min", 0.0), ("p05", 0.05), ("median", 0.5), ("max", 1.0))
    }
    worst_row = None
    if worst is not None:
        r = worst[1]
        worst_row = {
            "run": r["run"],
            "min_funnel_margin": r["min_funnel_margin"],
            "first_violation_s": r["first_violation_s"],
            "diverged_at_s": r["diverged_at_s"],
            "params": {c: r[c] for c in plan.param_columns},
        }
    return {
        "sweep": plan.name,
        "runs_total": plan.total,
        "runs_done": n,
        "funnel_held": held,
        "held_fraction": held / n if n else None,
        "diverged": diverged,
        "min_funnel_margin": quant,
        "worst_run": worst_row,
        "held_vs_param": tables,
    }


def _fmt(x, spec=".3f") -> str:
    return "-" if x is None else format(x, spec)


def format_summary(s: dict) -> str:
    """The printed summary: a few lines a person reads at the end of a sweep."""
    q = s["min_funnel_margin"]
    if s["flown_now"]:
        how = f"{s['engine']} engine" + (
            f", {s['workers']} worker{'s' if s['workers'] != 1 else ''}" if s["workers"] else ""
        )
        before = s["runs_done"] - s["flown_now"]
        what = f"{s['flown_now']} flown now" + (f", {before} already done" if before else "") + f"; {how}"
    else:
        what = "nothing left to fly"
    lines = [
        f"sweep {s['sweep']}: {s['runs_done']}/{s['runs_total']} runs ({what})",
        f"funnel held: {s['funnel_held']}/{s['runs_done']} runs ({100 * (s['held_fraction'] or 0):.1f} %)"
        + (f", {s['diverged']} diverged" if s["diverged"] else ""),
        f"min funnel margin: min {_fmt(q['min'])}, 5 % {_fmt(q['p05'])}, median {_fmt(q['median'])}",
    ]
    w = s["worst_run"]
    if w is not None:
        what = (
            f"diverged at {_fmt(w['diverged_at_s'], '.3f')} s"
            if w["diverged_at_s"] is not None
            else f"margin {_fmt(w['min_funnel_margin'])}"
            + (
                f", first violation at {_fmt(w['first_violation_s'], '.3f')} s"
                if w["first_violation_s"] is not None
                else ""
            )
        )
        params = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in w["params"].items())
        lines.append(f"worst run {w['run']}: {what}" + (f"; {params}" if params else ""))
    if s["flown_now"]:
        lines.append(f"wall time {s['wall_s']:.1f} s, {s['flown_now'] / s['wall_s']:.1f} runs/s")
    return "\n".join(lines)


def _yerr(frac, ci):
    """Error-bar lengths from the interval; rounding can put an end a hair inside the point."""
    return np.clip(np.vstack([frac - ci[:, 0], ci[:, 1] - frac]), 0.0, None)


def _file_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def write_figures(s: dict, plan, store, out: Path) -> list[Path]:
    """held_vs_<param>.png per swept parameter (a panel per column) and margin_hist.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    written = []
    tables = s["held_vs_param"]
    for p in plan.params:
        cols = [c for c in p.columns if c in tables]
        if not cols:
            continue
        ncol = min(3, len(cols))
        nrow = -(-len(cols) // ncol)
        fig, axes = plt.subplots(nrow, ncol, squeeze=False, figsize=(4.2 * ncol, 3.0 * nrow + 0.6), sharey=True)
        for ax, c in zip(axes.flat, cols):
            t = tables[c]
            frac = np.array([np.nan if f is None else f for f in t["held_fraction"]])
            ci = np.array([[np.nan, np.nan] if x is None else x for x in t["held_fraction_95ci"]])
            if "bins" in t:
                b = np.array(t["bins"])
                x = b.mean(axis=1)
                width = b[:, 1] - b[:, 0]
                ax.bar(x, frac, width=0.9 * width, color="tab:blue", alpha=0.7)
                ax.errorbar(x, frac, yerr=_yerr(frac, ci), fmt="none", ecolor="k", capsize=2)
            else:
                x = np.arange(len(t["values"]))
                ax.bar(x, frac, width=0.7, color="tab:blue", alpha=0.7)
                ax.errorbar(x, frac, yerr=_yerr(frac, ci), fmt="none", ecolor="k", capsize=2)
                ax.set_xticks(x, [f"{v:.4g}" if isinstance(v, float) else str(v) for v in t["values"]])
            for xi, r in zip(x, t["runs"]):
                ax.annotate(str(r), (xi, 0.02), ha="center", fontsize="x-small", color="w" if r else "k")
            ax.set_ylim(0.0, 1.05)
            ax.set_xlabel(c + {"scale": " (factor)", "add": " (offset)"}.get(p.op, ""))
            ax.grid(True, alpha=0.3)
        for ax in axes[:, 0]:
            ax.set_ylabel("fraction held")
        for ax in list(axes.flat)[len(cols) :]:
            ax.set_visible(False)
        fig.suptitle(f"{s['sweep']}: runs that held the bounds (95 % interval; n per bar)")
        fig.tight_layout()
        path = out / f"held_vs_{_file_name(p.name)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    q = s["min_funnel_margin"]
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    if q["min"] is not None:
        lo, hi = q["min"], q["max"]
        edges = np.linspace(lo, hi if hi > lo else lo + 1e-9, 41)
        counts = np.zeros(40, dtype=int)
        for row in store.rows(["min_funnel_margin", "diverged_at_s"]):
            m = row["min_funnel_margin"]
            if m is not None and row["diverged_at_s"] is None:
                counts[int(np.clip(np.searchsorted(edges, m, side="right") - 1, 0, 39))] += 1
        ax.stairs(counts, edges, fill=True, alpha=0.7)
        if lo < 0.0 < hi or lo == 0.0:
            ax.axvline(0.0, color="tab:red", linewidth=1.0, label="bound (margin 0)")
            ax.legend(loc="upper left", fontsize="small")
    ax.set_xlabel("min funnel margin, min over axes and time of 1 - |z1|")
    ax.set_ylabel("runs")
    ax.grid(True, alpha=0.3)
    note = f", {s['diverged']} diverged (not shown)" if s["diverged"] else ""
    ax.set_title(f"{s['sweep']}: {s['runs_done']} runs{note}")
    fig.tight_layout()
    path = out / "margin_hist.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written
