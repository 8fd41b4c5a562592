"""Every measured number in README.md and docs/*.md, regenerated from the code.

    python -m ppc_mav.docs_figures                  # measure, print the blocks
    python -m ppc_mav.docs_figures --write          # ... and rewrite docs/figures.json, the blocks and docs/figures/*.png
    python -m ppc_mav.docs_figures --bench --write  # the machine's timings instead: docs/bench.json and its blocks
    python -m ppc_mav.docs_figures --render         # only re-render every page from docs/figures.json and docs/bench.json

The page's measured tables and paragraphs live between markers
``<!-- BEGIN docs_figures:NAME -->`` and ``<!-- END docs_figures:NAME -->``;
they are rendered from ``docs/figures.json``, which this module writes from
fresh runs. ``tests/test_docs_figures.py`` checks that the page holds
exactly what the committed numbers render to, and re-measures the cheap
part of them (compiled runs, the feasibility bound) against the stored
values within :data:`TOLERANCE`; ``-m bench`` re-measures all of it.

Nothing in ``figures.json`` is machine-dependent (wall times are not written
to the pages). The timings of the README and ``docs/sitl.md`` are measured by
:mod:`ppc_mav.docs_bench` into ``docs/bench.json``, with the machine they ran
on; their blocks are rendered from that file the same way, and the test
checks the pages against it (it cannot re-measure them).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
DOCS = ROOT / "docs"
PAGE = DOCS / "paper-decisions.md"
SWEEPS_PAGE = DOCS / "sweeps.md"
SITL_PAGE = DOCS / "sitl.md"
README = ROOT / "README.md"
STORE = DOCS / "figures.json"
BENCH_STORE = DOCS / "bench.json"
FIGURES = DOCS / "figures"

#: Steady-state windows: the metrics window of the configs, and a late one
#: that Case 2's slow saturated transient no longer reaches.
WINDOWS_S = ((5.0, 30.0), (20.0, 30.0))
#: |e| (rad, every axis) below which a run counts as settled.
SETTLED_RAD = 1e-3
#: Initial-roll offsets (rad) of the rounding-sensitivity batch: 64 runs whose
#: initial states differ by multiples of 1e-13 rad.
ROUNDING_STEP_RAD = 1e-13
ROUNDING_RUNS = 64

#: How close a re-measurement must come to a stored value. Runs of the
#: inverse law and the feasibility bound are deterministic to rounding: 1e-6
#: relative. The projection law (48) amplifies rounding (a 1e-13 rad change of
#: the initial state moves Case 2's margin over the whole range of the
#: rounding batch), so its numbers are held to that batch's spread instead.
TOLERANCE = {"exact_rel": 1e-6, "projection_abs_margin": 3e-3, "projection_rel": 0.5}


# ------------------------------------------------------------------ runs
@dataclasses.dataclass(frozen=True)
class Row:
    """One row of the claims table: a config, changes to it, an engine."""

    key: str
    label: str
    config: str
    engine: str = "compiled"
    changes: tuple = ()  #: (dotted attribute path, value) pairs
    cheap: bool = False  #: re-measured by the default test

    def scenario(self):
        from .config import load_scenario

        s = load_scenario(CONFIGS / self.config)
        for path, value in self.changes:
            s = _replace_path(s, path.split("."), value)
        return s


def _replace_path(obj, parts, value):
    if len(parts) == 1:
        return dataclasses.replace(obj, **{parts[0]: value})
    return dataclasses.replace(obj, **{parts[0]: _replace_path(getattr(obj, parts[0]), parts[1:], value)})


ROWS = (
    Row("case1", "Case 1 (`paper_case1.toml`, projection law)", "paper_case1.toml"),
    Row(
        "case1_inverse",
        'Case 1, `law = "inverse"` (`paper_case1_inverse_law.toml`)',
        "paper_case1_inverse_law.toml",
        cheap=True,
    ),
    Row("case2", "Case 2 (`paper_case2.toml`, u_b = 0.3), compiled engine", "paper_case2.toml", cheap=True),
    Row("case2_numpy", "Case 2, numpy engine", "paper_case2.toml", engine="numpy"),
    Row(
        "case2_inverse",
        'Case 2, `law = "inverse"`',
        "paper_case2.toml",
        changes=(("controller_params.law", "inverse"),),
        cheap=True,
    ),
    Row(
        "case2_omega0", "Case 2, Omega = 0", "paper_case2.toml", changes=(("plant_params.rotor_speed_sum_rad_s", 0.0),)
    ),
    Row(
        "case2_omega2",
        "Case 2, Omega = 2 rad/s",
        "paper_case2.toml",
        changes=(("plant_params.rotor_speed_sum_rad_s", 2.0),),
    ),
    Row(
        "case2_omega5",
        "Case 2, Omega = 5 rad/s",
        "paper_case2.toml",
        changes=(("plant_params.rotor_speed_sum_rad_s", 5.0),),
    ),
    Row(
        "case2_no_gamma",
        "Case 2, `gamma_in_error = false`",
        "paper_case2.toml",
        changes=(("controller_params.saturation.gamma_in_error", False),),
    ),
    Row(
        "case2_physical",
        "Case 2, physical gyroscopic signs (`paper_case2_physical_gyro.toml`)",
        "paper_case2_physical_gyro.toml",
    ),
    Row("case1_uncertain", "Case 1, uncertain inertias (`paper_case1_uncertain.toml`)", "paper_case1_uncertain.toml"),
    Row(
        "baseline", "Baseline PID on Case 1 (`paper_case1_baseline.toml`)", "paper_case1_baseline.toml", engine="numpy"
    ),
)


def _worst(d: dict) -> tuple[str, float] | tuple[None, None]:
    vals = {k: v for k, v in d.items() if v is not None}
    if not vals:
        return None, None
    k = max(vals, key=vals.get)
    return k, vals[k]


def measure_row(row: Row) -> dict:
    """The claims-table numbers of one row, from a fresh run."""
    from .analysis.metrics import compute_metrics, transformed_error
    from .sim.closed_loop import simulate

    s = row.scenario()
    with np.errstate(all="ignore"):
        r = simulate(s, engine=row.engine)
    ts = r.timeseries
    m = compute_metrics(ts, transient_s=s.run.transient_s, diverged_at_s=r.diverged_at_s)
    margin_axis = min(m["min_funnel_margin_per_axis"], key=lambda k: m["min_funnel_margin_per_axis"][k])
    j = ts.axis_names.index(margin_axis)
    k = int(np.argmin(1.0 - np.abs(transformed_error(ts)[:, j])))
    out = {
        "engine": r.engine,
        "held": m["funnel_held"],
        "diverged_at_s": m["diverged_at_s"],
        "first_violation_s": m["first_violation_s"],
        "min_margin": m["min_funnel_margin"],
        "min_margin_axis": margin_axis,
        "min_margin_t_s": float(ts.t[k]),
        "max_abs_u": max(m["max_abs_u"].values()),
        "max_abs_v": max(m["max_abs_v"].values()),
        "reversals_per_s": _worst(m["input_reversals_per_s"])[1],
        "settled_s": None,
        "windows": {},
    }
    for a, b in WINDOWS_S:
        w = (ts.t >= a) & (ts.t <= b)
        if r.diverged_at_s is None and np.count_nonzero(w) > 1:
            rms = np.sqrt(np.mean(ts.e[w] ** 2, axis=0))
            out["windows"][f"{a:g}-{b:g}"] = {n: float(x) for n, x in zip(ts.axis_names, rms)}
    if r.diverged_at_s is None:
        outside = np.flatnonzero(np.any(np.abs(ts.e) > SETTLED_RAD, axis=1))
        if outside.size == 0:
            out["settled_s"] = float(ts.t[0])
        elif outside[-1] + 1 < ts.t.size:
            out["settled_s"] = float(ts.t[outside[-1] + 1])  # else it never settled: None
    if m["observer_rms_error"] is not None and r.diverged_at_s is None:
        out["observer_rms"] = m["observer_rms_error"]
        if ts.delta_true is not None:
            late = ts.t >= s.run.transient_s
            out["disturbance_amplitude"] = {
                n: float(np.max(np.abs(ts.delta_true[late, -1, i]))) for i, n in enumerate(ts.axis_names)
            }
    if ts.w_norm is not None and np.any(np.isfinite(ts.w_norm)):
        out["max_w_norm"] = {n: float(np.nanmax(ts.w_norm[:, -1, i])) for i, n in enumerate(ts.axis_names)}
    return out


def measure_rounding() -> dict:
    """Case 2's min margin over runs whose initial roll differs by multiples
    of 1e-13 rad, for each law (the compiled batch; 2 s covers the minimum)."""
    from .sim.batch import fly_metrics

    base = Row("x", "", "paper_case2.toml").scenario()
    base = dataclasses.replace(base, run=dataclasses.replace(base.run, duration_s=2.0, transient_s=1.0))
    out = {}
    for law in ("projection", "inverse"):
        s = dataclasses.replace(base, controller_params=dataclasses.replace(base.controller_params, law=law))
        runs = []
        for i in range(ROUNDING_RUNS):
            x0 = list(s.initial_state)
            x0[0] += i * ROUNDING_STEP_RAD
            runs.append(dataclasses.replace(s, initial_state=tuple(x0)))
        margins = np.array([row["min_funnel_margin"] for row in fly_metrics(runs, engine="compiled")])
        out[law] = {"min": float(margins.min()), "median": float(np.median(margins)), "max": float(margins.max())}
    return out


def measure_cap() -> dict:
    """The yaw cap of :mod:`ppc_mav.analysis.feasibility` from the paper's
    psi0 = 9 and from its mirror psi0 = -9, and the frozen-rate test."""
    from .analysis.feasibility import constant_rate_condition, yaw_cap

    base = Row("x", "", "paper_case2.toml").scenario()
    p = base.plant_params
    perf = base.performance
    ub = base.controller_params.saturation.bound
    authority = ub / p.inertia_kg_m2[2]
    out = {
        "authority_rad_s2": authority,
        "roll_authority_rad_s2": ub * p.arm_length_m / p.inertia_kg_m2[0],
        "gyro_rate_per_omega": p.rotor_inertia_kg_m2 / p.inertia_kg_m2[0],
        "k2": list(base.controller_params.gains[1]),
    }
    for name, psi0 in (("plus", 9.0), ("minus", -9.0)):
        x0 = list(base.initial_state)
        x0[2] = psi0
        s = dataclasses.replace(base, initial_state=tuple(x0))
        cap = yaw_cap(s)
        # on the 1 kHz sample times the runs are judged at
        on = np.abs(cap.t * s.run.control_rate_hz - np.round(cap.t * s.run.control_rate_hz)) < 1e-6
        k = int(np.argmin(cap.cap[on]))
        ref = s.reference
        e0_rate = x0[5] - ref.derivatives(0.0, 1)[1][2]
        rho0, rho_inf, lam = perf.rho0[2], perf.rho_inf[2], perf.decay_per_s[2]
        rho_d0, rho_dd0 = -lam * (rho0 - rho_inf), lam * lam * (rho0 - rho_inf)
        d0 = s.make_plant().derivative(0.0, np.array(x0), np.zeros(3))[5]
        closing = -rho_d0 + np.sign(psi0) * e0_rate  # how fast |e| and its bound meet: -(rho - |e|)'(0)
        left, right = constant_rate_condition(rho0 - abs(psi0), closing, authority, d0, rho_dd0)
        out[name] = {
            "psi0": psi0,
            "min_cap": cap.min_cap,
            "min_cap_t_s": cap.min_cap_t_s,
            "min_cap_samples": float(cap.cap[on][k]),
            "min_cap_samples_t_s": float(cap.t[on][k]),
            "infeasible_from_s": cap.infeasible_from_s,
            "closing_rate": float(closing),
            "condition_left": float(left),
            "condition_right": float(right),
        }
    return out


def _sweep(name: str, tmp: Path) -> dict:
    from .sweep import read_rows, run_sweep

    res = run_sweep(CONFIGS / name, tmp / name, workers=None, progress=False, figures=False)
    return {"summary": res.summary, "rows": list(read_rows(tmp / name))}


def measure_sweeps(figures: Path | None) -> dict:
    """`ppc-mav sweep` over the two sweep files of Case 2, kept as the tables
    of the page (and a figure each when ``figures`` is given)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        breaks = _sweep("sweep_case2_breaks.toml", Path(tmp))
        gyro = _sweep("sweep_case2_gyro.toml", Path(tmp))
    s = breaks["summary"]
    out["breaks"] = {
        "runs": s["runs_done"],
        "held": s["funnel_held"],
        "diverged": s["diverged"],
        "by_param": {
            c: {"values": t["values"], "held": t["held"], "runs": t["runs"]} for c, t in s["held_vs_param"].items()
        },
        "nominal": {
            r["controller.ppc.law"]: r["funnel_held"]
            for r in breaks["rows"]
            if (
                r["omega_rad_s"],
                r["initial_roll_rad"],
                r["initial_pitch_rad"],
                r["initial_yaw_rad"],
                r["control_rate_hz"],
                r["plant_inertia"],
            )
            == (1.0, 4.5, 4.5, 9.0, 1000.0, 1.0)
        },
        "plus_yaw_by_law_rate": _held_table(
            breaks["rows"], lambda r: r["initial_yaw_rad"] > 0, ("controller.ppc.law", "control_rate_hz")
        ),
        # the paper's setting but for one quantity at a time
        "paper_by_rate": _held_table(
            breaks["rows"],
            lambda r: (
                (
                    r["omega_rad_s"],
                    r["initial_roll_rad"],
                    r["initial_pitch_rad"],
                    r["initial_yaw_rad"],
                    r["plant_inertia"],
                )
                == (1.0, 4.5, 4.5, 9.0, 1.0)
            ),
            ("controller.ppc.law", "control_rate_hz"),
        ),
        "mirrored_pitch_by_omega": _held_table(
            breaks["rows"],
            lambda r: (
                (
                    r["initial_roll_rad"],
                    r["initial_pitch_rad"],
                    r["initial_yaw_rad"],
                    r["control_rate_hz"],
                    r["plant_inertia"],
                )
                == (4.5, -4.5, 9.0, 1000.0, 1.0)
            ),
            ("controller.ppc.law", "omega_rad_s"),
        ),
    }
    grid = {}
    for r in gyro["rows"]:
        key = f"{r['roll_gyro_sign']:+g}|{r['rotor_inertia_kg_m2']:g}|{r['controller.ppc.law']}"
        grid.setdefault(key, {})[f"{r['omega_rad_s']:g}"] = r["funnel_held"]
    out["gyro"] = grid
    with tempfile.TemporaryDirectory() as tmp:
        example = _sweep("sweep_case1_inertia.toml", Path(tmp))
    s = example["summary"]
    worst = s["worst_run"]
    out["sweep_example"] = {
        k: s[k] for k in ("sweep", "runs_total", "runs_done", "funnel_held", "diverged", "min_funnel_margin")
    }
    out["sweep_example"]["worst_run"] = worst
    out["sweep_example"]["worst_yaw_margin_at_t0"] = 1.0 - abs(worst["params"]["initial_yaw_rad"]) / 10.0
    if figures is not None:
        _figure_breaks(out["breaks"], figures / "case2_breaks.png")
    return out


def _held_table(rows, keep, cols) -> dict:
    table: dict = {}
    for r in rows:
        if keep(r):
            k = "|".join(f"{r[c]:g}" if isinstance(r[c], float) else str(r[c]) for c in cols)
            h, n = table.get(k, (0, 0))
            table[k] = (h + bool(r["funnel_held"]), n + 1)
    return {k: list(v) for k, v in table.items()}


# --------------------------------------------------------------- figures
def _figure_breaks(b: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = list(b["by_param"])
    fig, axes = plt.subplots(1, len(params), figsize=(2.1 * len(params) + 1.0, 3.2), sharey=True)
    for ax, c in zip(axes, params):
        t = b["by_param"][c]
        frac = [h / n for h, n in zip(t["held"], t["runs"])]
        x = np.arange(len(frac))
        ax.bar(x, frac, color="tab:blue", alpha=0.75)
        ax.set_xticks(
            x,
            [f"{v:g}" if isinstance(v, float) else str(v) for v in t["values"]],
            rotation=45 if len(x) > 3 else 0,
            fontsize="small",
        )
        ax.set_xlabel(c.replace("controller.ppc.", ""), fontsize="small")
        ax.set_ylim(0.0, 1.0)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel("fraction of runs that held")
    fig.suptitle(f"Case 2 (u_b = 0.3), {b['runs']} runs: the fraction holding the bounds, per swept value")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def figure_cap(path: Path) -> None:
    """The yaw margin cap from psi0 = +9 and -9 beside what the two laws reach."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .analysis.feasibility import yaw_cap
    from .analysis.metrics import transformed_error
    from .sim.closed_loop import simulate

    base = Row("x", "", "paper_case2.toml").scenario()
    base = dataclasses.replace(base, run=dataclasses.replace(base.run, duration_s=1.0, transient_s=0.5))
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 3.6), sharey=True)
    for ax, psi0 in zip(axes, (9.0, -9.0)):
        x0 = list(base.initial_state)
        x0[2] = psi0
        s = dataclasses.replace(base, initial_state=tuple(x0))
        cap = yaw_cap(s, horizon_s=1.0)
        ax.plot(cap.t, cap.cap, color="k", linewidth=1.6, label="cap: best any |u_psi| <= 0.3 can do")
        for law, style in (("projection", "tab:orange"), ("inverse", "tab:blue")):
            sl = dataclasses.replace(s, controller_params=dataclasses.replace(s.controller_params, law=law))
            with np.errstate(all="ignore"):
                r = simulate(sl, engine="compiled")
            ts = r.timeseries
            ax.plot(
                ts.t,
                1.0 - np.abs(transformed_error(ts)[:, 2]),
                color=style,
                linewidth=1.0,
                label=f"1 - |z1| yaw, law {law}",
            )
        ax.axhline(0.0, color="tab:red", linewidth=1.0)
        ax.set_ylim(-0.3, 0.35)
        ax.set_xlim(0.0, 1.0)
        ax.set_xlabel("time [s]")
        ax.set_title(f"psi0 = {psi0:g} rad (initial bound 10 rad)", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("yaw funnel margin [-]")
    axes[0].legend(loc="upper right", fontsize="x-small")
    fig.suptitle("Case 2, yaw: no input within the bound keeps a larger margin than the cap")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------- measure
def measure(*, cheap_only: bool = False, figures: Path | None = None) -> dict:
    """All the numbers (``cheap_only``: the rows marked cheap and the cap)."""
    rows = [r for r in ROWS if r.cheap or not cheap_only]
    data = {"rows": {r.key: measure_row(r) for r in rows}, "cap": measure_cap()}
    if not cheap_only:
        data["rounding"] = measure_rounding()
        data.update(measure_sweeps(figures))
        if figures is not None:
            figure_cap(figures / "case2_yaw_cap.png")
    return data


# ----------------------------------------------------------------- render
def _g(x, spec=".3g") -> str:
    return "-" if x is None else format(x, spec)


def _e(x) -> str:
    """A small number as 1.2e-5."""
    if x is None:
        return "-"
    mant, exp = f"{x:.1e}".split("e")
    return f"{mant}e{int(exp)}"


def _verdict(r) -> str:
    if r["diverged_at_s"] is not None:
        return f"**no**, diverges at {r['diverged_at_s']:.2f} s"
    return "yes" if r["held"] else "**no**"


def _worst_window(r, key) -> str:
    w = r["windows"].get(key)
    return "-" if not w else _e(max(w.values()))


def render_claims(d: dict) -> str:
    head = (
        "| Run | Bounds held | Min margin `1 - |z1|` (axis, t) | First violation | max `|u|` applied "
        "| max `|v|` commanded | RMS error 5-30 s (worst axis) | RMS error 20-30 s | Settled (`|e| < 1e-3`) "
        "| Input reversals /s |"
    )
    lines = [head, "|" + "---|" * 10]
    for row in ROWS:
        r = d["rows"].get(row.key)
        if r is None:
            continue
        margin = (
            f"{r['min_margin']:.4f} ({r['min_margin_axis']}, {r['min_margin_t_s']:.3f} s)"
            if r["min_margin"] is not None and r["min_margin"] > -1.0
            else ("below -1" if r["min_margin"] is not None else "-")
        )
        lines.append(
            f"| {row.label} | {_verdict(r)} | {margin} | "
            f"{'none' if r['first_violation_s'] is None else format(r['first_violation_s'], '.3f') + ' s'} | "
            f"{_g(r['max_abs_u'], '.4g')} | {_g(r['max_abs_v'], '.4g')} | {_worst_window(r, '5-30')} | "
            f"{_worst_window(r, '20-30')} | {'never' if r['settled_s'] is None else format(r['settled_s'], '.2f') + ' s'} | "
            f"{'-' if r['diverged_at_s'] is not None or r['reversals_per_s'] is None else format(r['reversals_per_s'], '.4g')} |"
        )
    return "\n".join(lines)


def render_steady(d: dict) -> str:
    c1, c2 = d["rows"]["case1"], d["rows"]["case2"]
    axes = ("roll", "pitch", "yaw")

    def ratios(key):
        return [c2["windows"][key][a] / c1["windows"][key][a] for a in axes]

    r5, r20 = ratios("5-30"), ratios("20-30")
    return (
        f"Case 2's steady state, measured in two windows (both with the projection law): "
        f"over t >= 5 s the per-axis RMS error is {min(r5):.0f} to {max(r5):.0f} times Case 1's, because that "
        f"window still holds Case 2's slow saturated transient (it settles below {SETTLED_RAD:g} rad only at "
        f"{c2['settled_s']:.1f} s, Case 1 at {c1['settled_s']:.2f} s); over 20-30 s, after it, Case 2's RMS errors "
        f"are {_e(min(c2['windows']['20-30'].values()))} to {_e(max(c2['windows']['20-30'].values()))} rad "
        f"against Case 1's {_e(min(c1['windows']['20-30'].values()))} to "
        f"{_e(max(c1['windows']['20-30'].values()))}, a ratio of {min(r20):.1f} to {max(r20):.1f} per axis."
    )


def render_margin(d: dict) -> str:
    rows, rnd, cap = d["rows"], d["rounding"], d["cap"]["plus"]
    return (
        f"| Yaw margin of Case 2 | value |\n|---|---|\n"
        f"| cap: the best any input with `|u_psi| <= 0.3` can do (`analysis/feasibility.py`), at 1 kHz samples "
        f"| {cap['min_cap_samples']:.5f} at t = {cap['min_cap_samples_t_s']:.3f} s |\n"
        f'| `law = "inverse"`, both engines | {rows["case2_inverse"]["min_margin"]:.5f} |\n'
        f"| projection law (48), compiled engine | {rows['case2']['min_margin']:.5f} |\n"
        f"| projection law (48), numpy engine | {rows['case2_numpy']['min_margin']:.5f} |\n"
        f"| projection law, {ROUNDING_RUNS} runs with the initial roll moved by multiples of "
        f"{ROUNDING_STEP_RAD:g} rad (min / median / max) "
        f"| {rnd['projection']['min']:.5f} / {rnd['projection']['median']:.5f} / {rnd['projection']['max']:.5f} |\n"
        f'| `law = "inverse"`, the same {ROUNDING_RUNS} runs '
        f"| {rnd['inverse']['min']:.5f} / {rnd['inverse']['median']:.5f} / {rnd['inverse']['max']:.5f} |"
    )


def _truth(c: dict) -> str:
    return "true" if c["condition_left"] < c["condition_right"] else "false"


def render_theorem3(d: dict) -> str:
    c = d["cap"]
    p, m = c["plus"], c["minus"]
    return (
        f"Yaw is `e'' = u_psi / Iz + d23(t) - yd3''(t)` exactly (Ix = Iy removes the drift; yaw has no "
        f"gyroscopic term), so `|u_psi| <= 0.3` gives at most {c['authority_rad_s2']:.1f} rad/s^2 of authority. "
        f"From psi0 = {p['psi0']:g} rad the error and the upper bound close at {p['closing_rate']:.2f} rad/s "
        f"across a gap of 1 rad; the frozen-rate test `closing^2 < 2 gap (authority - |d| + rho'')` reads "
        f"{p['condition_left']:.1f} < {p['condition_right']:.1f}, {_truth(p)}, and the exact cap's minimum is "
        f"{p['min_cap']:.5f} at t = {p['min_cap_t_s']:.3f} s. From psi0 = {m['psi0']:g} rad, also inside the "
        f"initial bound of 10, the yaw rate of the reference points the error *towards* the lower bound: they "
        f"close at {m['closing_rate']:.2f} rad/s, the test reads {m['condition_left']:.1f} < "
        f"{m['condition_right']:.1f}, {_truth(m)}, and the cap is negative from t = {_g(m['infeasible_from_s'], '.3f')} s "
        f"(minimum {m['min_cap']:.3f} at {m['min_cap_t_s']:.2f} s): no input within the bound keeps that error "
        f"inside the funnel, whatever the controller."
    )


def render_breaks(d: dict) -> str:
    b = d["breaks"]
    lines = [
        f"{b['runs']} runs of 10 s, {b['held']} held the bounds, {b['diverged']} diverged. "
        f"The paper's own setting (Omega = 1, errors [4.5, 4.5, 9], 1 kHz, nominal inertia) held with "
        + ", ".join(f"the {law} law: {'yes' if ok else 'no'}" for law, ok in sorted(b["nominal"].items()))
        + ".",
        "",
        "| Swept | value: runs held / runs |",
        "|---|---|",
    ]
    for c, t in b["by_param"].items():
        cells = ", ".join(
            f"{v:g}: {h}/{n}" if isinstance(v, float) else f"{v}: {h}/{n}"
            for v, h, n in zip(t["values"], t["held"], t["runs"])
        )
        lines.append(f"| `{c}` | {cells} |")
    yaw = b["by_param"]["initial_yaw_rad"]
    minus = dict(zip(yaw["values"], yaw["held"])).get(-9.0)
    lines += [
        "",
        "With psi0 = +9 only" + (" (psi0 = -9 never holds)" if minus == 0 else "") + ", by law and control rate:",
        "",
        "| law, control rate | runs held / runs |",
        "|---|---|",
    ]
    for k, (h, n) in sorted(b["plus_yaw_by_law_rate"].items()):
        law, rate = k.split("|")
        lines.append(f"| {law}, {rate} Hz | {h}/{n} |")

    def held(table, law, x):
        h, n = table.get(f"{law}|{x}", (0, 0))
        return "held" if n and h == n else "**fails**"

    rates = sorted({float(k.split("|")[1]) for k in b["paper_by_rate"]})
    omegas = sorted({float(k.split("|")[1]) for k in b["mirrored_pitch_by_omega"]})
    k2 = d["cap"]["k2"]
    poles = ", ".join(f"{1.0 - k * 4e-3:.2f}" for k in k2)
    lines += [
        "",
        f"The control rate: with the command held over a step, `z_2` of `u = b^-1 w` obeys "
        f"`z_2(k+1) ~ (1 - k2 dt) z_2(k)`, so the paper's k2 = {', '.join(f'{k:g}' for k in k2)} need "
        f"`dt < 2/k2`, a loop faster than {max(k2) / 2:g} Hz. At 250 Hz the factors are {poles} (roll, "
        f"pitch, yaw): roll and pitch grow by |1 - k2 dt| per step until the command overflows, which "
        f"under saturation (u stays clipped, the plant stays finite) takes the same number of steps "
        f"whatever Omega or the inertia, hence the same divergence time in every such run.",
    ]
    lines += [
        "",
        "The paper's setting with one quantity changed: the control rate (left), and Omega from "
        "errors [4.5, -4.5, 9] at 1 kHz (right):",
        "",
        "| law | "
        + " | ".join(f"{r:g} Hz" for r in rates)
        + " | "
        + " | ".join(f"[4.5, -4.5, 9], Omega = {o:g}" for o in omegas)
        + " |",
        "|" + "---|" * (1 + len(rates) + len(omegas)),
    ]
    for law in ("projection", "inverse"):
        lines.append(
            f"| {law} | "
            + " | ".join(held(b["paper_by_rate"], law, f"{r:g}") for r in rates)
            + " | "
            + " | ".join(held(b["mirrored_pitch_by_omega"], law, f"{o:g}") for o in omegas)
            + " |"
        )
    return "\n".join(lines)


def render_gyro(d: dict) -> str:
    g = d["gyro"]
    omegas = sorted({float(o) for v in g.values() for o in v})
    head = "| signs (roll, pitch), Jr, law | " + " | ".join(f"Omega = {o:g}" for o in omegas) + " |"
    lines = [head, "|" + "---|" * (len(omegas) + 1)]
    for key in sorted(g, key=lambda k: (k.split("|")[0] != "+1", -float(k.split("|")[1]), k.split("|")[2])):
        sign, jr, law = key.split("|")
        signs = "(+, +) printed" if sign == "+1" else "(-, +) physical"
        lines.append(
            f"| {signs}, Jr = {float(jr):g}, {law} | "
            + " | ".join("held" if g[key][f"{o:g}"] else "**fails**" for o in omegas)
            + " |"
        )
    return "\n".join(lines)


def render_prose(d: dict) -> str:
    r = d["rows"]
    c1, c1i, c2, c2i = r["case1"], r["case1_inverse"], r["case2"], r["case2_inverse"]
    obs = c1.get("observer_rms", {})
    amp = c1.get("disturbance_amplitude", {})
    cap = d["cap"]
    unc = r["case1_uncertain"]
    return (
        f"* **Case 1.** The bounds hold and the observer converges (RMS estimate error after 5 s "
        f"{_g(min(obs.values()), '.2g')}-{_g(max(obs.values()), '.2g')} rad/s^2 against a lumped disturbance of "
        f"up to {_g(min(amp.values()), '.2g')}-{_g(max(amp.values()), '.2g')} rad/s^2). The inputs do *not* "
        f"stay free of chattering with the printed law (48): evaluated at 1 kHz it settles into a period-2 cycle "
        f"(the direction of `z2` flips each step and the rank-one projection follows it), reversing the input "
        f"{c1['reversals_per_s']:.0f} times a second. With `u = b^-1 w`, which satisfies the same (49), the input "
        f"is smooth ({c1i['reversals_per_s']:.2g} reversals/s) and the late RMS error is "
        f"{max(c1['windows']['20-30'].values()) / max(c1i['windows']['20-30'].values()):.0f} times smaller. The "
        f"initial input is thousands (max |u| {c1['max_abs_u']:.0f} and {c1i['max_abs_u']:.0f}; N on roll and "
        f"pitch, N m on yaw) with either law: `k1 = 60`, `k2 = 600` against a 4.5 rad initial error.\n"
        f"* **Case 2.** The applied input stays within `u_b = 0.3` (by construction of `sat`) while the commanded "
        f"`v` reaches {c2['max_abs_v']:.0f}, and the bounds hold, with a margin of {c2['min_margin']:.4f} on "
        f"{c2['min_margin_axis']} at Omega = 1 rad/s ({c2i['min_margin']:.4f} with `u = b^-1 w`). The claim is "
        f"fragile in Omega, which the paper does not give: at 2 rad/s the roll error leaves the funnel at "
        f"{r['case2_omega2']['first_violation_s']:.2f} s; at 5 rad/s the unstable gyroscopic mode "
        f"({cap['gyro_rate_per_omega']:.2f} 1/s per rad/s of Omega) outgrows the "
        f"{cap['roll_authority_rad_s2']:.1f} rad/s^2 of roll authority that `u_b = 0.3` leaves, and the error "
        f"leaves at {r['case2_omega5']['first_violation_s']:.2f} s. With the other definition of `z_n` (no "
        f"`gamma`), the bounds fail at {r['case2_no_gamma']['first_violation_s']:.2f} s.\n"
        f"* **Parametric uncertainty** (`paper_case1_uncertain.toml`: true inertias +25 %, -15 %, +10 %). The "
        f"bounds {'hold' if unc['held'] else 'do not hold'}. The mismatch `(B_true - B_nom) u` is large during "
        f"the high-gain start; the NN weight norms reach {unc['max_w_norm']['roll']:.0f}, "
        f"{unc['max_w_norm']['pitch']:.0f} and {unc['max_w_norm']['yaw']:.0f} (roll, pitch, yaw; "
        f"{c1['max_w_norm']['roll']:.2g}, {c1['max_w_norm']['pitch']:.2g} and {c1['max_w_norm']['yaw']:.2g} "
        f"without the mismatch), and the RMS estimate error after 5 s is "
        f"{unc['observer_rms']['yaw']:.3g} rad/s^2 on yaw against {unc['observer_rms']['roll']:.2g} on roll: "
        f"the yaw estimate does not settle. The NN's second input is the observer's own derivative "
        f"estimate, which carries `Delta_hat`, so large weights close a one-step loop through it; this is our "
        f"reading of the unspecified `varsigma_i` (NOTES point 12), and the first place to look when changing it."
    )


def render_sweep_example(d: dict) -> str:
    s = d["sweep_example"]
    q, w = s["min_funnel_margin"], s["worst_run"]
    params = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in w["params"].items())
    held = s["funnel_held"]
    return (
        "```\n"
        f"sweep {s['sweep']}: {s['runs_done']}/{s['runs_total']} runs (...)\n"
        f"funnel held: {held}/{s['runs_done']} runs ({100 * held / s['runs_done']:.1f} %)"
        + (f", {s['diverged']} diverged" if s["diverged"] else "")
        + "\n"
        f"min funnel margin: min {q['min']:.3f}, 5 % {q['p05']:.3f}, median {q['median']:.3f}\n"
        f"worst run {w['run']}: margin {w['min_funnel_margin']:.3f}; {params}\n"
        "wall time ... s, ... runs/s\n"
        "```\n\n"
        f"({s['runs_done']} runs of 10 s; the engine, worker count and wall time, elided here, depend on the machine "
        f"(one machine's: below). {'Every run held' if held == s['runs_done'] else f'{held} runs held'}: "
        f"within +-20 % on each axis of the plant's inertia and from initial errors up to 75 % (roll, pitch) and 80 % (yaw) of the "
        f"initial bound. The smallest margin, {w['min_funnel_margin']:.3f}, is "
        + (
            "the one its initial yaw error leaves at t = 0"
            if abs(w["min_funnel_margin"] - s["worst_yaw_margin_at_t0"]) < 1e-3
            else "reached after t = 0"
        )
        + f" (1 - |psi0|/rho0 = {s['worst_yaw_margin_at_t0']:.3f}).)"
    )


BLOCKS = {
    "claims": render_claims,
    "steady": render_steady,
    "prose": render_prose,
    "margin": render_margin,
    "theorem3": render_theorem3,
    "breaks": render_breaks,
    "gyro": render_gyro,
}
#: Blocks that live on another page than docs/paper-decisions.md.
OTHER_PAGES = {"sweep_example": (SWEEPS_PAGE, render_sweep_example)}


def _bench_blocks() -> dict:
    """name -> (page, renderer) of the blocks rendered from ``docs/bench.json``."""
    from . import docs_bench as b

    return {
        "bench": (README, b.render_readme_bench),
        "bench_offline_step": (README, b.render_readme_offline_step),
        "times": (README, b.render_readme_times),
        "pair": (SITL_PAGE, b.render_sitl_pair),
        "pair_prose": (SITL_PAGE, b.render_sitl_pair_prose),
        "parts": (SITL_PAGE, b.render_sitl_parts),
        "agreement": (SITL_PAGE, b.render_sitl_agreement),
        "actuator_loss": (SITL_PAGE, b.render_sitl_actuator_loss),
        "failsafes": (SITL_PAGE, b.render_sitl_failsafes),
        "sweep_speed": (SWEEPS_PAGE, b.render_sweeps_speed),
    }


def render(page: Path = PAGE, figures: dict | None = None, bench: dict | None = None) -> dict[str, str]:
    """The generated blocks of ``page``: those of the results from ``figures``
    (default: the stored docs/figures.json), those of the machine's timings
    from ``bench`` (default: the stored docs/bench.json)."""
    out = {}
    if page == PAGE:
        figures = figures if figures is not None else json.loads(STORE.read_text())
        out.update({name: f(figures) for name, f in BLOCKS.items()})
    for name, (p, f) in OTHER_PAGES.items():
        if p == page:
            figures = figures if figures is not None else json.loads(STORE.read_text())
            out[name] = f(figures)
    for name, (p, f) in _bench_blocks().items():
        if p == page:
            bench = bench if bench is not None else json.loads(BENCH_STORE.read_text())
            out[name] = f(bench)
    return out


PAGES = (PAGE, SWEEPS_PAGE, README, SITL_PAGE)


_BLOCK = re.compile(r"(<!-- BEGIN docs_figures:(\w+) -->\n)(.*?)(<!-- END docs_figures:\2 -->)", re.DOTALL)


def page_blocks(text: str) -> dict[str, str]:
    """The generated blocks of a page, by name (their text without markers)."""
    return {m.group(2): m.group(3).rstrip("\n") for m in _BLOCK.finditer(text)}


def rewrite(text: str, blocks: dict[str, str]) -> str:
    missing = set(blocks) - set(page_blocks(text))
    if missing:
        raise ValueError(f"no markers for block(s) {', '.join(sorted(missing))}")
    return _BLOCK.sub(lambda m: m.group(1) + blocks[m.group(2)] + "\n" + m.group(4), text)


def _clean(x):
    """JSON-ready: numpy scalars to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _store(data: dict) -> str:
    return json.dumps(_clean(data), indent=1, sort_keys=True) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ppc_mav.docs_figures", description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the store, the pages' blocks (and the figures)")
    ap.add_argument(
        "--bench",
        nargs="*",
        metavar="PART",
        help="measure the machine's timings (docs/bench.json: the README's bench and times tables and "
        "docs/sitl.md's tables) instead of the code's results (docs/figures.json); PARTs: only those "
        "(step_cost batch pair pair_loaded parts times), the others kept from docs/bench.json; "
        "none: all but times",
    )
    ap.add_argument(
        "--render",
        action="store_true",
        help="measure nothing: rewrite every page's blocks from the stored docs/figures.json and docs/bench.json",
    )
    args = ap.parse_args(argv)
    if args.render:
        for page in PAGES:
            page.write_text(rewrite(page.read_text(), render(page)))
        print(f"rendered {', '.join(str(p.relative_to(ROOT)) for p in PAGES)}", file=sys.stderr)
        return 0
    if args.bench is not None:
        from . import docs_bench

        parts = tuple(args.bench) or docs_bench.DEFAULT_PARTS
        keep = json.loads(BENCH_STORE.read_text()) if BENCH_STORE.exists() else None
        print(f"measuring {', '.join(parts)} (load average {os.getloadavg()[0]:.2f})", file=sys.stderr)
        save = (lambda d: BENCH_STORE.write_text(_store(d))) if args.write else None
        store, text = BENCH_STORE, _store(docs_bench.measure(parts, keep=keep, save=save))
        data = json.loads(text)
        kwargs = {"bench": data}
    else:
        store = STORE
        text = _store(measure(figures=FIGURES if args.write else None))
        data = json.loads(text)  # render what the stored file renders to, exactly
        kwargs = {"figures": data}
    if args.write:
        store.write_text(text)  # first: a page that cannot be rendered leaves the measurement kept
        print(f"wrote {store.relative_to(ROOT)}", file=sys.stderr)
    for page in PAGES:
        blocks = render(page, **kwargs) if args.write else _render_only(page, kwargs)
        for name, block in blocks.items():
            print(f"--- {name}\n{block}\n")
        if args.write:
            page.write_text(rewrite(page.read_text(), blocks))
    if args.write:
        print(f"rewrote the blocks of {', '.join(str(p.relative_to(ROOT)) for p in PAGES)}", file=sys.stderr)
    return 0


def _render_only(page: Path, kwargs: dict) -> dict[str, str]:
    """The blocks of ``page`` that come from the store just measured."""
    full = render(page, **kwargs)
    if "bench" in kwargs:
        names = {n for n, (p, _) in _bench_blocks().items() if p == page}
    else:
        names = set(full) - {n for n, (p, _) in _bench_blocks().items() if p == page}
    return {n: full[n] for n in names}


if __name__ == "__main__":
    raise SystemExit(main())
