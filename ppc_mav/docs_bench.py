"""The machine-dependent figures of the docs: measured once, committed, rendered.

    python -m ppc_mav.docs_figures --bench --write   # measure into docs/bench.json, re-render the pages
    python -m ppc_mav.docs_figures --render          # only re-render every page from the committed files

Timings belong to the machine that took them, so no test can re-measure
them on a shared, loaded machine. Instead :func:`measure` writes them to
``docs/bench.json`` with the CPU, its core count, the load average before
each part, the UTC date and the command; the README's bench table and the
measured tables of ``docs/sitl.md`` are rendered from that file by the
functions here, through the block markers of :mod:`ppc_mav.docs_figures`,
and ``tests/test_docs_figures.py`` checks that the pages hold exactly what
the committed file renders to. A quieter run of the same command replaces
the file and the tables together.

The file's ``step_cost``, ``batch``, ``pair`` and ``machine_info`` sections
are those of ``ppc-mav bench --out DIR`` (the same functions, the same
defaults), so the README's table prints what ``ppc-mav bench`` prints;
``parts`` is this module's own: each piece of one lockstep step timed alone.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: The scenarios, as the README names them (relative to the repository).
BENCH_CONFIG = "configs/paper_case1.toml"
PAIR_CONFIG = "configs/paper_case1_inverse_law.toml"
COMMAND = "python -m ppc_mav.docs_figures --bench --write"
#: Calls per timing and timings per part (the best is kept: the least disturbed).
PART_CALLS = 2000
PART_REPEATS = 7
#: Lockstep steps flown before the parts are timed (the controller in MISSION, funnel past its start).
PART_WARMUP_STEPS = 2000


def _instance() -> int:
    """The pair's instance (its ports), from the pid as the e2e tests pick
    theirs: away from ``ppc-mav bench``'s default 60, which another run on
    the machine may hold."""
    return 70 + os.getpid() % 40


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _best_us(fn, calls: int = PART_CALLS, repeats: int = PART_REPEATS) -> float:
    """Best of ``repeats`` of the mean cost (us) of ``calls`` calls of ``fn()``."""
    clock = time.perf_counter
    best = math.inf
    for _ in range(repeats):
        t0 = clock()
        for _ in range(calls):
            fn()
        best = min(best, (clock() - t0) / calls)
    return best * 1e6


def step_parts(config: str = PAIR_CONFIG) -> dict:
    """Microseconds per call of each piece of one lockstep step, in one
    process, on the state a flight of :data:`PART_WARMUP_STEPS` steps
    reached: the pieces the vehicle's and the SITL's code call, and beside
    them the general paths still in the code (pymavlink's codec, the
    reference's numpy derivatives), measured the same way. Also the whole
    step of each side in the loop (:func:`ppc_mav.bench_pair.in_process`)."""
    import numpy as np

    from sitl.server import Sitl

    from .autopilot.vehicle import Vehicle
    from .bench_pair import in_process
    from .config import load_scenario
    from .kernels.controller import measured_state
    from .mavlink.codec import Codec

    path = str(ROOT / config)
    in_process(path, steps=500)  # the first call loads the compiled kernels: not a step's cost
    whole = in_process(path, steps=5000)
    s = load_scenario(path)
    s = dataclasses.replace(s, autopilot=dataclasses.replace(s.autopilot, autostart="mission"))
    vehicle = Vehicle(s, s.autopilot)
    sim = Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)
    try:
        for _ in range(PART_WARMUP_STEPS):
            data = sim.state_datagram()
            vehicle.on_sim_datagram(data, 0.0)
            answer = [d for link, d in vehicle.take_outgoing() if link == "sim"][-1]
            sim.advance(sim.actuator_in(answer, sim.t_us()))
        data = sim.state_datagram()
        vehicle.on_sim_datagram(data, 0.0)
        answer = [d for link, d in vehicle.take_outgoing() if link == "sim"][-1]
        stamp = sim.t_us()
        link = vehicle.sim_link
        general = Codec(1, 1)
        t, x, ref = vehicle.t, vehicle._x(), vehicle.ref
        mission_t = t - vehicle.reference.mission_t0
        controls = [0.0] * 16
        ctrl, state = vehicle.attitude.ctrl, vehicle.attitude.ctrl_state
        schedule = vehicle.schedule
        due_free_t = t  # every stream due at t was taken by the step at t
        u = sim.actuator_in(answer, stamp)
        truth_us = _best_us(sim.truth_datagram) / sim.truth_every
        # the measurement of the next state, against the one taken (what the step does with a new ATTITUDE)
        values = tuple(float(v) for v in vehicle.euler.tolist() + vehicle.body_rates.tolist())
        prev, measured = vehicle.euler.copy(), np.empty(9)
        x6, hot = np.ascontiguousarray(x.reshape(6)), state.copy()
        parts = {
            "decode_state": _best_us(lambda: link.parse_datagram(data)),
            "decode_state_pymavlink": _best_us(lambda: general.parse_datagram(data)),
            "measurement": _best_us(lambda: measured_state(prev, False, *values, measured)),
            "measurement_plain": _best_us(lambda: vehicle._measure_plain(False, values)),
            "mission_reference": _best_us(lambda: vehicle.reference.mission.derivatives2(mission_t)),
            "mission_reference_numpy": _best_us(lambda: s.reference.derivatives(mission_t, 2)),
            # the hot path's call: in place, the funnel check in it (the same t: no time passes between calls)
            "control_law": _best_us(lambda: ctrl.step_checked(hot, t, x6, ref)),
            "control_law_functional": _best_us(lambda: ctrl.step(state, t, x, ref)),
            "encode_answer": _best_us(lambda: link.encode_hil_actuator_controls(stamp, controls, 129, 0)),
            "encode_answer_pymavlink": _best_us(
                lambda: general.encode(general.mav.hil_actuator_controls_encode(stamp, controls, 129, 0))
            ),
            "telemetry_nothing_due": _best_us(lambda: schedule.take_due(due_free_t)),
            "sitl_state_datagram": _best_us(sim.state_datagram),
            "sitl_decode_answer": _best_us(lambda: sim.actuator_in(answer, stamp)),
            "sitl_truth_per_step": truth_us,
            "sitl_physics": _best_us(lambda: sim.advance(u), calls=500),
        }
        law = f"{type(ctrl).__name__}.step_checked"
        if sim.diverged_at is not None or not np.all(np.isfinite(sim.air.state())):
            # a held state would time the diverged path, not the physics
            raise RuntimeError(f"the rig diverged while its physics was timed ({config}, constant input)")
    finally:
        sim.close()
    return {"config": config, "law": law, "whole_step_in_loop": whole, "us": parts}


#: What :func:`measure` can measure, by name; ``--bench NAME ...`` measures
#: only those and keeps the rest of the committed file.
PARTS = (
    "step_cost",
    "batch",
    "pair",
    "pair_loaded",
    "parts",
    "agreement",
    "failsafes",
    "actuator_loss",
    "sweep",
    "times",
)
#: The commands of the README's Times table (names of ``scripts/first_run_times.py``). Not
#: ``bench_smoke`` nor ``tests``: their cold runs take minutes more each, and
#: ``scripts/first_run_times.py --only bench_smoke tests`` times them the same way.
TIMES_COMMANDS = ("demo", "run_case1", "run_case2", "sweep")
#: The sweep whose speed docs/sweeps.md gives (its example).
SWEEP = "configs/sweep_case1_inertia.toml"
#: Parts measured by default: ``times`` (cold numba compiles of whole
#: commands, minutes) only when named.
DEFAULT_PARTS = PARTS[:-1]
#: The actuator-loss flights of ``tests/e2e/test_reliability.py``: levels, seconds, seeds.
LOSS_LEVELS = (0.0, 0.05, 0.2)
LOSS_SECONDS = 3.0
LOSS_SEED = 17
_LOSS_FLIGHTS = """
import json, pathlib, sys, tempfile
from tests.e2e.test_reliability import fly_with_actuator_loss
levels, seconds, seed = json.loads(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
with tempfile.TemporaryDirectory() as tmp:
    rows = [fly_with_actuator_loss(pathlib.Path(tmp), loss, seconds, seed=seed + k) for k, loss in enumerate(levels)]
print(json.dumps(rows))
"""


def _busy_loop():
    """A CPU-bound child process (a Python busy loop); the caller stops it."""
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def pair_loaded(config: str = PAIR_CONFIG) -> dict:
    """The pair part of ``ppc-mav bench`` with one more CPU-bound process
    running (a Python busy loop started here and stopped after): how each
    way of waiting does when a third process wants a core."""
    from .bench_pair import run as run_pair

    hog = _busy_loop()
    try:
        return run_pair(str(ROOT / config), seconds=10.0, instance=_instance())
    finally:
        hog.kill()
        hog.wait()


def times() -> dict:
    """``scripts/first_run_times.py``'s table (the README's Times): each
    command cold (an empty numba cache) and warm, as its ``--json`` writes it."""
    import json
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "times.json"
        script = str(ROOT / "scripts" / "first_run_times.py")
        cmd = [sys.executable, script, "--json", str(out), "--instance", str(_instance()), "--only", *TIMES_COMMANDS]
        subprocess.run(cmd, cwd=ROOT)
        return json.loads(out.read_text())


#: The flight of ``tests/e2e/test_lockstep.py``'s comparison with the offline loop.
AGREEMENT_SECONDS = 5.0


def agreement(config: str = PAIR_CONFIG) -> dict:
    """The largest angle difference between the pair in lockstep (``ppc-mav
    sitl --speed 0 --record``, real processes and sockets) and the offline
    numpy loop over :data:`AGREEMENT_SECONDS`, as ``tests/e2e/test_lockstep.py``
    measures it. Lockstep makes it independent of timing; it is here because
    it needs the pair."""
    import subprocess
    import sys
    import tempfile

    import numpy as np

    from .config import load_scenario
    from .sim.closed_loop import simulate

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "pair.npz"
        cmd = [sys.executable, "-m", "ppc_mav.cli", "sitl", str(ROOT / config), "--instance", str(_instance())]
        cmd += ["--autostart", "mission", "--speed", "0", "--duration", str(AGREEMENT_SECONDS), "--record", str(out)]
        subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=300, check=True)
        y_pair = np.load(out)["x"][:, :3]
    s = load_scenario(ROOT / config)
    s = dataclasses.replace(s, run=dataclasses.replace(s.run, duration_s=AGREEMENT_SECONDS, transient_s=1.0))
    y_off = simulate(s, engine="numpy").timeseries.y[: len(y_pair)]
    return {
        "config": config,
        "seconds": AGREEMENT_SECONDS,
        "max_angle_difference_rad": float(np.abs(y_pair - y_off).max()),
    }


def sweep_speed() -> dict:
    """Wall time of the example sweep of docs/sweeps.md, flown as ``ppc-mav
    sweep`` flies it (default workers and engine) into a fresh folder."""
    import tempfile

    from .sweep import run_sweep

    with tempfile.TemporaryDirectory() as tmp:
        s = run_sweep(ROOT / SWEEP, Path(tmp) / "out", progress=False, figures=False).summary
    return {"sweep": SWEEP, **{k: s[k] for k in ("runs_done", "flown_now", "wall_s", "engine", "workers")}}


def failsafes() -> list[dict]:
    """``python -m tests.e2e.failsafe_times``: a real pair in real time, each
    failsafe's reaction against its setting."""
    import json
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "failsafes.json"
        subprocess.run([sys.executable, "-m", "tests.e2e.failsafe_times", "--json", str(out)], cwd=ROOT, timeout=600)
        return json.loads(out.read_text())


def actuator_loss() -> dict:
    """The flights of ``tests/e2e/test_reliability.py``'s actuator-loss test
    (its own function, in a child process): the paper's Case 1, inverse law,
    as a MISSION in real time without lockstep, the impairment proxy dropping
    the given fraction of HIL_ACTUATOR_CONTROLS."""
    import json
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", _LOSS_FLIGHTS, json.dumps(LOSS_LEVELS), str(LOSS_SECONDS), str(LOSS_SEED)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=True,
    )
    return {"seconds": LOSS_SECONDS, "rows": json.loads(proc.stdout.strip().splitlines()[-1])}


def measure(parts=DEFAULT_PARTS, keep: dict | None = None, save=None) -> dict:
    """The machine-dependent figures named in ``parts``, as ``ppc-mav bench``
    measures them (its defaults), plus :func:`step_parts` and the others of
    :data:`PARTS`; the parts not named are taken from ``keep`` (the committed
    file). Each part carries the UTC date and the load average (1, 5, 15 min)
    from just before it, and the command; ``save(out)`` is called after each
    part."""
    from .bench import batch_throughput, run_benchmarks
    from .bench_machine import machine
    from .bench_pair import run as run_pair
    from .sim import compiled

    unknown = set(parts) - set(PARTS)
    if unknown:
        raise ValueError(f"unknown bench part(s) {', '.join(sorted(unknown))}; the parts are {', '.join(PARTS)}")
    host = machine()
    if keep and tuple(parts) != PARTS:
        was = keep.get("machine_info", {})
        if (was.get("cpu"), was.get("cores")) != (host["cpu"], host["cores"]):
            raise ValueError(
                f"docs/bench.json was measured on {was.get('cpu')} ({was.get('cores')} cores), this is "
                f"{host['cpu']} ({host['cores']} cores): measure every part here ({', '.join(PARTS)}), "
                f"not some of them"
            )
    out = dict(keep or {})
    command = COMMAND.replace("--bench", "--bench " + " ".join(parts)) if tuple(parts) != DEFAULT_PARTS else COMMAND
    out["command"] = COMMAND  # all parts but times; each part's own is under measured
    out["machine_info"] = host
    out["note"] = (
        "Timings of a shared machine: each part gives the load average (1, 5, 15 min) just before it; "
        "figures taken under load are pessimistic. A quieter run of the same command replaces them."
    )
    out.setdefault("measured", {})

    def run(name, fn):
        out["measured"][name] = {
            "command": command,
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "load_average": _load(),
        }
        out[name] = fn()
        if save is not None:
            save(out)  # a part that fails later leaves this one kept

    for name in parts:
        if name == "step_cost":

            def offline():
                rows = run_benchmarks(str(ROOT / BENCH_CONFIG), seconds=5.0, rotorpy_seconds=1.0)
                for r in rows:
                    if "config" in r:
                        r["config"] = BENCH_CONFIG  # as the README names it, not this checkout's path
                return rows

            run(name, offline)
        elif name == "batch":
            run(name, lambda: batch_throughput(str(ROOT / BENCH_CONFIG)) if compiled.available() else None)
        elif name == "pair":
            run(name, lambda: run_pair(str(ROOT / PAIR_CONFIG), seconds=10.0, instance=_instance()))
        elif name == "pair_loaded":
            run(name, pair_loaded)
        elif name == "parts":
            run(name, step_parts)
        elif name == "agreement":
            run(name, agreement)
        elif name == "failsafes":
            run(name, failsafes)
        elif name == "actuator_loss":
            run(name, actuator_loss)
        elif name == "sweep":
            run(name, sweep_speed)
        elif name == "times":
            run(name, times)
    out["measured"]["end"] = {"date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "load_average": _load()}
    return out


# ----------------------------------------------------------------- render
#: How the pages name each way of waiting (``bench_pair.WAITS``).
WAIT_LABELS = {
    "select": "block in select",
    "spin": "busy-poll, then select",
    "spin+yield": "busy-poll yielding, then select (default)",
}


def _when(d: dict, part: str) -> str:
    m = d["measured"][part]
    one, five, fifteen = m["load_average"]
    return f"{m['date_utc'][:10]}, load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1 / 5 / 15 min) before it"


def _machine(d: dict) -> str:
    m = d["machine_info"]
    return f"{m['cpu']}, {m['cores']} cores"


def render_readme_bench(d: dict) -> str:
    """The README's bench table: what ``ppc-mav bench`` prints for these parts."""
    from .bench import format_batch, format_rows
    from .bench_pair import format_report

    parts = [format_rows(d["step_cost"])]
    if d.get("batch"):
        parts.append(format_batch(d["batch"]))
    parts.append(format_report(d["pair"]))
    return (
        f"On {_machine(d)} (the development machine, shared with other work), `ppc-mav bench` "
        f"printed, for the offline step ({_when(d, 'step_cost')}), the batch engines and the pair "
        f"({_when(d, 'pair')}):\n\n```\n" + "\n\n".join(parts) + "\n```\n\n"
        f"(`{d['measured']['pair']['command']}` measured these into `docs/bench.json` and wrote this table; "
        f"on a loaded machine they move by tens of percent from run to run.)"
        + (
            ""
            if any(r["engine"] == "rotorpy" for r in d["step_cost"])
            else " RotorPy was not installed for this measurement: its row, and the speed-up against it, "
            "appear when it is (`pip install -e '.[rotorpy]'`)."
        )
    )


def render_readme_offline_step(d: dict) -> str:
    by = {r["engine"]: r for r in d["step_cost"]}
    fast = by.get("compiled") or by["numpy"]
    return (
        f"`ppc-mav run configs/paper_case1.toml --out runs/paper_case1` flies the same\n"
        f"controller offline, in one process, at {fast['us_per_step']:.2g} us per step ({fast['engine']} "
        f"engine, measured as in [Commands](#commands));"
    )


def render_readme_times(d: dict) -> str:
    t = d.get("times")
    if not t:
        return "(not measured yet: `python -m ppc_mav.docs_figures --bench times --write`)"
    lines = [
        f"Wall time on {_machine(d)}, first run (an empty numba cache: every kernel compiles) and later "
        f"runs, from `scripts/first_run_times.py` as `{d['measured']['times']['command']}` runs it "
        f"({_when(d, 'times')}; on a shared machine the "
        f"figures move by tens of percent):",
        "",
        "| command | first run (cold numba cache) | later runs |",
        "|---|---|---|",
    ]
    for r in t["rows"]:
        bad = "" if r["exit_cold"] == r["exit_warm"] == 0 else " (failed)"
        lines.append(f"| `{r['command']}` | {r['cold_s']:.0f} s | {r['warm_s']:.0f} s{bad} |")
    if any(r["exit_cold"] or r["exit_warm"] for r in t["rows"]):
        lines += [
            "",
            "(failed: the command exited non-zero in one of its two runs; `python scripts/first_run_times.py "
            "--only NAME` prints why.)",
        ]
    return "\n".join(lines)


def _pair_table(p: dict) -> list[str]:
    lines = [
        "| waiting | floor: pymavlink ping-pong | pair, lockstep | pair / floor | real-time factor |",
        "|---|---|---|---|---|",
    ]
    for w, label in WAIT_LABELS.items():
        if w in p["pair"]:
            lines.append(
                f"| {label} | {p['floor'][w]['round_trips_per_s']:.0f} round trips/s | "
                f"{p['pair'][w]['steps_per_s']:.0f} steps/s | {p['pair_over_floor'][w]:.2f} | "
                f"{p['real_time_factor_at_1khz'][w]:.1f} |"
            )
    return lines


def render_sitl_pair(d: dict) -> str:
    p = d["pair"]
    lines = [
        f"The pair part of `ppc-mav bench` (1 kHz, Case 1 with `u = b^-1 w`, {p['seconds']:g} simulated "
        f"seconds as fast as possible, each row floor then pair, {p['repeats']} rounds, medians) on "
        f"{_machine(d)}, {_when(d, 'pair')}:",
        "",
        *_pair_table(p),
    ]
    if d.get("pair_loaded"):
        lines += [
            "",
            f"The same with one more CPU-bound process on the machine (a Python busy loop; {_when(d, 'pair_loaded')}):",
            "",
            *_pair_table(d["pair_loaded"]),
        ]
    lines += ["", f"(`{d['measured']['pair']['command']}` measured these into `docs/bench.json` and wrote the tables.)"]
    return "\n".join(lines)


def _us(rt_per_s: float) -> float:
    return 1e6 / rt_per_s


def _rank(p: dict) -> list[str]:
    """The ways of waiting, fastest pair first."""
    return sorted(p["pair"], key=lambda w: -p["pair"][w]["steps_per_s"])


def render_sitl_pair_prose(d: dict) -> str:
    """What the pair tables show, said from their numbers (so a quiet and a
    loaded measurement each get the sentences that hold for them)."""
    p = d["pair"]
    f = p["floor"]
    sel, spin = _us(f["select"]["round_trips_per_s"]), _us(f["spin"]["round_trips_per_s"])
    load = d["measured"]["pair"]["load_average"][0]
    cores = d["machine_info"]["cores"]
    text = (
        f"How a process waits decides more than its compute. The select floor's round trip took {sel:.0f} us "
        f"against {spin:.0f} us busy-polling"
    )
    if sel > spin:
        text += f": each of its two wake-ups cost some {(sel - spin) / 2:.0f} us"
    else:
        text += (
            f": with a load average of {load:.1f} on {cores} cores a spinner holds a core another process "
            f"wants, and waits its turn for it"
        )
    text += (
        f". In select those wake-ups set the pace: the pair ran at "
        f"{p['pair']['select']['steps_per_s'] / f['select']['round_trips_per_s']:.2f} of that floor, "
        f"{p['pair']['select']['steps_per_s'] / 1000:.1f}x real time here. Fastest first, the pair ran "
        + ", ".join(
            f"{WAIT_LABELS[w].replace(' (default)', '')} ({p['pair'][w]['steps_per_s']:.0f} steps/s)" for w in _rank(p)
        )
    )
    loaded = d.get("pair_loaded")
    if loaded:
        text += "; with the busy loop besides, " + ", ".join(
            f"{WAIT_LABELS[w].replace(' (default)', '')} ({loaded['pair'][w]['steps_per_s']:.0f})"
            for w in _rank(loaded)
        )
    text += (
        ". Plain busy-polling holds both cores while the two processes wait, so it is the way of waiting "
        "that most needs idle cores; polling with `sched_yield` after each empty poll gives the core away "
        "and falls back to select, and both processes default to it (`spin_us`: 300 us for the autopilot, "
        "1 ms for the SITL, then select)."
    )
    fast = p["floor_fast_codec"]
    text += (
        f" The floor with the project's own codec instead of pymavlink did "
        f"{fast['round_trips_per_s']:.0f} round trips/s ({fast['wait']}), {_us(fast['round_trips_per_s']):.0f} us "
        f"a round trip: what the loopback link and the waiting cost without pymavlink."
    )
    least, default = p.get("least"), fast["wait"]  # least: absent from measurements taken before it
    if least:
        text += (
            f" Over it the pair ({default}) did {p['pair'][default]['steps_per_s'] / fast['round_trips_per_s']:.2f} "
            f"of the floor, and the least pair, which runs only the fast codec and the compiled kernels of a step "
            f"(measurement, reference, the law with its funnel check, the physics with its divergence test: "
            f"`bench_pair.least`), {least['steps_per_s']:.0f} steps/s, "
            f"{least['steps_per_s'] / fast['round_trips_per_s']:.2f} of it. What the pair adds to the least is the "
            f"vehicle's own per-step Python around those kernels: the datagram checks, the commander's failsafe "
            f"checks, the mode's dispatch, the ground truth and the telemetry."
        )
    return text


def render_sitl_parts(d: dict) -> str:
    s = d["parts"]
    u, w = s["us"], s["whole_step_in_loop"]
    lines = [
        f"Where a step goes, in one process (`ppc_mav.docs_bench.step_parts`: each piece timed alone, "
        f"best of {PART_REPEATS} x {PART_CALLS} calls, after {PART_WARMUP_STEPS} steps of "
        f"`{s['config']}` in MISSION; the whole steps from `bench_pair.in_process`; us per step; "
        f"{_when(d, 'parts')}):",
        "",
        "| | what the pair runs | the general path still in the code |",
        "|---|---|---|",
        f"| autopilot, whole step (in the loop) | {w['autopilot']:.1f} | |",
        f"| decode ATTITUDE + SYSTEM_TIME | {u['decode_state']:.2f} (`fastcodec`) | "
        f"{u['decode_state_pymavlink']:.1f} (pymavlink) |",
        f"| measurement: angles unwrapped, Euler rates | {u['measurement']:.2f} (compiled, same bits) | "
        f"{u['measurement_plain']:.2f} (plain floats) |",
        f"| mission reference | {u['mission_reference']:.2f} (`harmonic_sums` compiled, same bits) | "
        f"{u['mission_reference_numpy']:.1f} (numpy) |",
        f"| control law call, funnel check | {u['control_law']:.2f} (`{s['law']}`, in place) | "
        f"{u['control_law_functional']:.2f} (`step`, a new state) |",
        f"| encode HIL_ACTUATOR_CONTROLS | {u['encode_answer']:.2f} (`fastcodec`) | "
        f"{u['encode_answer_pymavlink']:.1f} (pymavlink) |",
        f"| telemetry schedule, nothing due | {u['telemetry_nothing_due']:.2f} | |",
        f"| SITL, whole step (in the loop) | "
        f"{w['sitl_state'] + w['sitl_truth'] + w['sitl_decode'] + w['sitl_advance']:.1f} | |",
        f"| SITL: state datagram | {u['sitl_state_datagram']:.2f} | |",
        f"| SITL: decode the answer | {u['sitl_decode_answer']:.2f} | |",
        f"| SITL: rig step, divergence test, next ATTITUDE's values (numba) | {u['sitl_physics']:.2f} "
        f"({w['sitl_advance']:.1f} in the loop) | |",
        f"| SITL: ground truth, per step | {u['sitl_truth_per_step']:.2f} | |",
    ]
    named = sum(u[k] for k in ("decode_state", "measurement", "mission_reference", "control_law", "encode_answer"))
    named += u["telemetry_nothing_due"]
    p = d["pair"]
    default = p["pair"]["spin+yield"]["steps_per_s"]
    lines += [
        "",
        f"The pieces named take {named:.1f} us of the autopilot's {w['autopilot']:.1f}; the other "
        f"{w['autopilot'] - named:.1f} us are the rest of its step (the checks of each state, the failsafe "
        f"checks, the mixer, the telemetry streams due -- 50 Hz ATTITUDE, "
        f"ATTITUDE_QUATERNION and the internals -- and the truth it forwards), not timed one by one here. "
        f"Both sides' compute in one process is "
        f"{w['autopilot'] + w['sitl_state'] + w['sitl_truth'] + w['sitl_decode'] + w['sitl_advance']:.0f} us "
        f"a step; in the two real processes (default waiting) a step took {_us(default):.0f} us of wall time, "
        f"the floor's round trip {_us(p['floor']['spin+yield']['round_trips_per_s']):.0f} us.",
    ]
    return "\n".join(lines)


def _sci(x: float) -> str:
    """3.42e-6, not 3.42e-06."""
    mant, exp = f"{x:.3g}".split("e") if "e" in f"{x:.3g}" else (f"{x:.3g}", None)
    return mant if exp is None else f"{mant}e{int(exp)}"


def _num(x, spec: str, scale: float = 1.0) -> str:
    return "-" if x is None else format(x * scale, spec)


def render_sitl_actuator_loss(d: dict) -> str:
    a = d["actuator_loss"]
    lines = [
        f"Lost actuator messages in that mode (`tests/e2e/test_reliability.py`, the seeded impairment proxy "
        f"between the autopilot and the SITL dropping the autopilot's HIL_ACTUATOR_CONTROLS; the SITL holds "
        f"the last command it got; the inverse-law Case 1 flown as a MISSION for {a['seconds']:g} s; the "
        f"margin is min(1 - |z1|) from the controller's internals recorded at 250 Hz by `ppc-mav log` while "
        f"the PPC law flew, the RMS tracking error over t >= 1 s; one flight per level, "
        f"{_when(d, 'actuator_loss')}):",
        "",
        "| loss asked | dropped | PPC law flew | min margin | min margin, t >= 1 s | RMS error, t >= 1 s "
        "| bounds held |",
        "|---|---|---|---|---|---|---|",
    ]
    faults = []
    for r in a["rows"]:
        c = r["counts"]
        held = r["funnel_held"] and not r["faults"] and not r["diverged"]
        why = "yes" if held else ("**no**: fallback to the baseline" if r["faults"] else "**no**")
        faults += r["faults"]
        lines.append(
            f"| {r['loss']:.0%} | {c['dropped'] / c['in']:.1%} of {c['in']} | {r['flown_s']:.2f} s | "
            f"{_num(r['min_margin'], '.3f')} | {_num(r['margin_settled'], '.3f')} | "
            f"{_num(r['rms_settled'], '.1f', 1e3)}{'' if r['rms_settled'] is None else ' mrad'} | {why} |"
        )
    if faults:
        lines += [
            "",
            f"A fallback is the vehicle's `PPC fault` (here: `{faults[0]}`...): the law left its bounds and "
            f"the baseline PID took over; the margins are those of the PPC law's part of the flight.",
        ]
    return "\n".join(lines)


def render_sitl_failsafes(d: dict) -> str:
    by = {}
    for r in d["failsafes"]:
        by.setdefault(r["what"], []).append(r)

    def ms(r):
        return f"{r['measured_s'] * 1e3:.3f} ms"

    off = sorted(by["offboard setpoints lost"], key=lambda r: r["setting_s"])
    gcs = by["ground station lost"][0]
    quiet = by["SITL link quiet"][0]
    within = all(r["within"] for r in d["failsafes"])
    return (
        f"Failsafe reaction times (`python -m tests.e2e.failsafe_times`, real time, 1 kHz; "
        f"{_when(d, 'failsafes')}): offboard loss with COM_OF_LOSS_T = {off[0]['setting_s']:g} s reacted after "
        f"{ms(off[0])} of simulation time"
        + "".join(f" ({r['setting_s']:g} s: {ms(r)})" for r in off[1:])
        + f"; ground-station loss with COM_DL_LOSS_T = {gcs['setting_s']:g} s after {ms(gcs)}; "
        + (
            "each within one step of its timeout"
            if all(r["within"] for r in off + [gcs])
            else "**not all within one step of the timeout**"
        )
        + f'. "SITL link lost" came {quiet["measured_s"] * 1e3:.0f} ms (wall) after the SITL was stopped, '
        f"against its {quiet['setting_s'] * 1e3:.0f} ms limit and the {quiet['setting_s'] / 2 * 1e3:.0f} ms "
        f"wall-clock tick" + ("." if within else " (**outside** what the test allows).")
    )


def render_sitl_agreement(d: dict) -> str:
    a = d["agreement"]
    return (
        "Nothing of this changes a number: the vehicle's fast path sends the same\n"
        "bytes as its general path (`tests/test_hot_path.py`), the compiled rig gives\n"
        "the numpy trajectory bit for bit, the lockstep codec's frames are\n"
        "pymavlink's byte for byte (`tests/test_fastcodec.py`), paced and\n"
        "as-fast-as-possible runs give the same SHA-256 of the actuator sequence, and\n"
        f"the pair agrees with the offline loop to {_sci(a['max_angle_difference_rad'])} rad over "
        f"{a['seconds']:g} s (MAVLink's\nfloat32 fields; `tests/e2e/test_lockstep.py`, measured "
        f"{d['measured']['agreement']['date_utc'][:10]})."
    )


def render_sweeps_speed(d: dict) -> str:
    s = d["sweep"]
    workers = f", {s['workers']} worker{'s' if s['workers'] != 1 else ''}" if s["workers"] else ""
    return (
        f"On {_machine(d)} ({_when(d, 'sweep')}) `ppc-mav sweep {s['sweep']}` flew its {s['flown_now']} runs "
        f"in {s['wall_s']:.1f} s, {s['flown_now'] / s['wall_s']:.1f} runs/s ({s['engine']} engine{workers}; "
        f"measured by `{d['measured']['sweep']['command']}` into `docs/bench.json`)."
    )
