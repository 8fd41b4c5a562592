"""ppc-mav: fly the prescribed-performance attitude controller offline, in a MAVLink SITL pair, and analyse the flights.

This module only wires the rings together."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _cmd_run(args) -> int:
    from tqdm import tqdm

    from .analysis.figures import write_figures
    from .analysis.metrics import compute_metrics, summary_table
    from .analysis.timeseries import save_timeseries
    from .config import load_scenario
    from .firstrun import Announcer
    from .sim.closed_loop import simulate

    scenario = load_scenario(args.config)
    out = Path(args.out) if args.out else Path("runs") / scenario.run.name
    out.mkdir(parents=True, exist_ok=True)
    # the compiled engine compiles (or loads) before its first progress report
    announce = Announcer("ppc-mav run", "offline engine", _offline_kernels(args.engine)).start()
    with tqdm(
        total=scenario.run.steps,
        unit="step",
        desc=scenario.run.name,
        disable=args.quiet,
        mininterval=0.5,
        file=sys.stderr,
        delay=0.5,
    ) as bar:

        def progress(done, total):
            announce.done()
            bar.update(done - bar.n)

        try:
            result = simulate(scenario, progress=progress, engine=args.engine)
        finally:
            announce.done()
    save_timeseries(out / "timeseries.npz", result.timeseries)
    metrics = compute_metrics(
        result.timeseries,
        transient_s=scenario.run.transient_s,
        wall_seconds=result.wall_seconds,
        diverged_at_s=result.diverged_at_s,
    )
    metrics["scenario"] = scenario.run.name
    metrics["config"] = str(args.config)
    metrics["controller"] = scenario.controller_kind
    metrics["engine"] = result.engine
    metrics["us_per_step"] = 1e6 * result.wall_seconds / max(result.steps, 1)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    units = getattr(scenario.make_model(), "input_units", "-")  # the model's own units of u
    figures = (
        []
        if args.no_figures
        else write_figures(
            result.timeseries, out, title=scenario.run.name, input_unit=units, steady_from_s=scenario.run.transient_s
        )
    )
    print(summary_table(metrics))
    print(f"wrote {out / 'metrics.json'}, {out / 'timeseries.npz'} and {len(figures)} figures in {out}/")
    return 0


def _offline_kernels(engine: str) -> tuple:
    """The numba dispatchers the offline compiled engine runs ((), without numba or with --engine numpy)."""
    from .sim import compiled

    if engine == "numpy" or not compiled.available():
        return ()
    from .kernels import lanes

    return (lanes.fly, lanes.sine_tables)


def _cmd_bench(args) -> int:
    from .bench import batch_throughput, format_batch, format_rows, run_benchmarks, write_report
    from .bench_machine import format_machine, load_average, machine

    smoke = args.smoke
    only = args.swarm or args.pair  # run just those
    if (args.swarm or (not only and not args.no_swarm)) and not smoke:  # before minutes of other figures
        from .config import load_scenario

        most = load_scenario(args.pair_config).autopilot.last_instance() + 1
        if not 1 <= args.swarm_max <= most:
            raise SystemExit(
                f"ppc-mav bench: --swarm-max must be 1-{most} (the vehicles' system ids), got {args.swarm_max}"
            )
    started = time.perf_counter()
    host = machine()
    print(format_machine(host))
    print("(figures taken while others use the machine are pessimistic: the load average is printed with each)")
    rows, batch, flops, pair_report, swarm_report = [], None, None, None, None
    if not only:
        seconds = 0.05 if smoke else args.seconds
        rows = run_benchmarks(args.config, seconds=seconds, rotorpy_seconds=0.05 if smoke else 1.0)
        print()
        print(f"one offline closed-loop step (controller, observer, physics), {args.config} (load {load_average()}):")
        print(format_rows(rows))
    if not only and not args.no_batch:
        from .bench_flops import format_report as format_flops
        from .bench_flops import report as flop_report

        sizes = (1, 64) if smoke else (1, 64, 1024, 4096)
        batch = batch_throughput(
            args.config,
            sizes,
            vehicle_steps=2e4 if smoke else 4e6,
            numpy_vehicle_steps=2e3 if smoke else 2e5,
            repeats=1 if smoke else 3,
        )
        print()
        print(f"batch engines, N vehicles at once (vehicle-steps per second; load {load_average()}):")
        print(format_batch(batch))
        measured = (host.get("measured_peak") or {}).get("gflops")
        flops = flop_report(args.config, batch, host["peak_gflops"], measured_gflops=measured)
        print()
        print(
            f"the batch kernel against the machine's peak ({host['peak_gflops'] or 0:.1f} GFLOP/s by the formula, "
            f"{measured or 0:.1f} measured; load {load_average()}):"
        )
        print(format_flops(flops))
    if args.pair or (not only and not args.no_pair):
        from .bench_pair import format_report
        from .bench_pair import run as run_pair_bench

        pair_report = run_pair_bench(
            args.pair_config, seconds=0.3 if smoke else args.pair_seconds, **({"round_trips": 300} if smoke else {})
        )
        print()
        print(
            f"lockstep through the SITL pair ({args.pair_config}, 1 kHz) against the bare pymavlink ping-pong "
            f"(load {load_average()}):"
        )
        print(format_report(pair_report))
    if args.swarm or (not only and not args.no_swarm):
        from .bench_swarm import format_report as format_swarm
        from .bench_swarm import run as run_swarm_bench

        print()
        print(
            f"a swarm in real time: K vehicles in one SITL process and one autopilot process per core ({args.pair_config}, 1 kHz):"
        )
        swarm_report = run_swarm_bench(
            args.pair_config,
            seconds=0.5 if smoke else args.swarm_seconds,
            max_count=2 if smoke else args.swarm_max,
            hosts=args.swarm_hosts,
        )
        print(format_swarm(swarm_report))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_report(
            rows, out / "bench.json", pair=pair_report, batch=batch, machine_info=host, flops=flops, swarm=swarm_report
        )
        print(f"wrote {out / 'bench.json'}")
    print(f"bench took {time.perf_counter() - started:.0f} s (load {load_average()})")
    return 0


def _cmd_analyze(args) -> int:
    from .analysis.figures import write_figures
    from .analysis.from_log import LogError, read_log
    from .analysis.metrics import compute_metrics, summary_table
    from .analysis.timeseries import save_timeseries

    if str(args.log).endswith(".ulg"):  # the onboard log: every control step
        from .analysis.analyze_ulog import run as analyze_ulog

        return analyze_ulog(args)
    try:
        ts, info = read_log(args.log)
    except LogError as exc:
        print(f"ppc-mav analyze: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    window = info.first_armed_s + args.transient
    if window >= info.last_s:
        window = info.first_armed_s + 0.5 * (info.last_s - info.first_armed_s)
        print(
            f"note: the flight is shorter than the {args.transient:g} s transient; "
            f"steady-state metrics from t = {window:.2f} s",
            file=sys.stderr,
        )
    from .analysis import events as events_mod

    events = events_mod.read_events(args.log)
    metrics = compute_metrics(ts, transient_s=window)
    metrics["events"] = events.as_dict()
    metrics.update(
        {
            "log": str(args.log),
            "messages": info.messages,
            "ppc_samples": info.ppc_samples,
            "truth_samples": info.truth_samples,
            "first_armed_s": info.first_armed_s,
            "torn_tail": info.torn_tail,
            "transient_after_arming_s": args.transient,
        }
    )
    if info.torn_tail:
        print(
            "note: the log's last record is torn (a recorder killed mid-write); read up to the last whole one",
            file=sys.stderr,
        )
    save_timeseries(out / "timeseries.npz", ts)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    from .analysis.figures import flight_input_units

    units = flight_input_units(ts.n_axes)
    figures = (
        []
        if args.no_figures
        else write_figures(ts, out, title=Path(args.log).stem, input_unit=units, steady_from_s=window)
    )
    for line in events.lines():
        print(line)
    print(events_mod.REFERENCE_NOTE)
    print(summary_table(metrics))
    print(f"wrote {out / 'metrics.json'}, {out / 'timeseries.npz'} and {len(figures)} figures in {out}/")
    return 0


def _cmd_demo(args) -> int:
    from .demo import run_demo

    return run_demo(
        Path(args.out), instance=args.instance, speed=args.speed, seconds=args.seconds, only=args.only, quiet=args.quiet
    )


def _scenario_for(args):
    import dataclasses

    from .config import load_scenario

    scenario = load_scenario(args.config)
    sitl = scenario.sitl
    changes = {}
    if getattr(args, "speed", None) is not None:
        changes["speed"] = args.speed
    if getattr(args, "no_lockstep", False):
        changes["lockstep"] = False
    if changes:
        sitl = dataclasses.replace(sitl, **changes)
    ap = scenario.autopilot
    if getattr(args, "autostart", None):
        ap = dataclasses.replace(ap, autostart=args.autostart)
    if getattr(args, "log_dir", None):
        ap = dataclasses.replace(ap, log_dir=args.log_dir)
    if getattr(args, "no_spin", False):
        ap = dataclasses.replace(ap, spin_us=0.0)
        sitl = dataclasses.replace(sitl, spin_us=0.0)
    return dataclasses.replace(scenario, sitl=sitl, autopilot=ap)


def _check_instances(prog: str, scenario, first: int, count: int) -> None:
    """One line and exit when vehicles ``first .. first + count - 1`` cannot
    all have a system id (the scenario's ``system_id`` plus the instance)."""
    ap = scenario.autopilot
    last = first + count - 1
    if first < 0 or last > ap.last_instance():
        ids = (
            f"system id {ap.system_id + first}"
            if count == 1
            else f"system ids {ap.system_id + first} to {ap.system_id + last}"
        )
        which = f"instance {first}" if count == 1 else f"instances {first} to {last}"
        raise SystemExit(
            f"ppc-mav {prog}: {which} would have {ids}; with system_id {ap.system_id} the instances go from 0 "
            f"to {ap.last_instance()}"
        )


def _cmd_autopilot(args) -> int:
    from .autopilot.process import main as autopilot_main

    scenario = _scenario_for(args)
    if args.count is not None:  # one process hosting K vehicles (ppc_mav/autopilot/swarm.py)
        if args.count < 1:
            raise SystemExit("ppc-mav autopilot: --count must be >= 1")
        _check_instances("autopilot", scenario, args.instance, args.count)
        from .autopilot.swarm import main as swarm_main

        return swarm_main(
            scenario,
            [scenario.autopilot.for_instance(i) for i in range(args.instance, args.instance + args.count)],
            stop_at_s=args.duration,
        )
    _check_instances("autopilot", scenario, args.instance, 1)
    return autopilot_main(scenario, scenario.autopilot.for_instance(args.instance), stop_at_s=args.duration)


def _cmd_sim(args) -> int:
    from sitl.server import main as sitl_main

    scenario = _scenario_for(args)
    if args.count is not None:  # one process stepping K airframes (sitl/swarm.py)
        if args.count < 1:
            raise SystemExit("ppc-mav sim: --count must be >= 1")
        _check_instances("sim", scenario, args.instance, args.count)
        from sitl.swarm import main as swarm_main

        from .launch import autopilot_hosts, host_ranges

        aps = [scenario.autopilot.for_instance(i) for i in range(args.instance, args.instance + args.count)]
        if args.autopilot_hosts is not None and args.autopilot_hosts < 1:
            raise SystemExit("ppc-mav sim: --autopilot-hosts must be >= 1")
        hosts = autopilot_hosts(args.count, args.autopilot_hosts)
        return swarm_main(
            scenario,
            scenario.sitl,
            [(a.sim_remote_port, a.sim_local_port, a.system_id) for a in aps],
            duration_s=args.duration,
            record=args.record,
            hosts=[k for _, k in host_ranges(args.instance, args.count, hosts)],
        )
    _check_instances("sim", scenario, args.instance, 1)
    ap = scenario.autopilot.for_instance(args.instance)
    actuator = scenario.sitl.actuator_port + 10 * args.instance if scenario.sitl.actuator_port else None
    return sitl_main(
        scenario,
        scenario.sitl,
        ap.sim_remote_port,
        ap.sim_local_port,
        ap.system_id,
        duration_s=args.duration,
        record=args.record,
        actuator_port=actuator,
    )


def _cmd_sitl(args) -> int:
    from .launch import autopilot_hosts, run_pair

    scenario = _scenario_for(args)  # validates the file before any process starts
    extra = []
    if args.speed is not None:
        extra += ["--speed", str(args.speed)]
    if args.no_lockstep:
        extra += ["--no-lockstep"]
    duration = ["--duration", str(args.duration)] if args.duration is not None else []
    extra += duration
    shared = args.count > 1 and not args.process_per_vehicle
    if shared and args.no_lockstep:
        raise SystemExit("ppc-mav sitl: the shared-process swarm runs in lockstep; add --process-per-vehicle")
    if args.record:
        if args.count != 1 and not shared:
            raise SystemExit("ppc-mav sitl: --record takes one vehicle (--count 1), or a swarm in shared processes")
        extra += ["--record", args.record]
    if args.count < 1:
        raise SystemExit("ppc-mav sitl: --count must be >= 1")
    _check_instances("sitl", scenario, args.instance, args.count)
    extra_ap = (["--autostart", args.autostart] if args.autostart else []) + duration
    extra_ap += ["--log-dir", args.log_dir] if args.log_dir else []
    if args.no_spin:
        extra += ["--no-spin"]
        extra_ap += ["--no-spin"]
    # a recording SITL writes its record on the way out: give it time to finish
    return run_pair(
        args.config,
        scenario,
        args.instance,
        args.count,
        extra,
        extra_ap,
        grace_s=120.0 if args.record else 3.0,
        shared=shared,
        autopilot_hosts=autopilot_hosts(args.count, args.autopilot_hosts),
    )


def _compile_for_sweep(path) -> None:
    """On a first run, compile the offline kernel here, once, before the
    workers start: each would otherwise compile the same kernel at the same
    time (twice the CPU on 2 cores); they then load it from the cache. A
    sweep file that cannot be read is left for run_sweep to report."""
    from .firstrun import cached, compiling

    kernels = _offline_kernels("auto")
    if not kernels or cached(kernels) is not False:
        return
    from .sim import compiled
    from .sweep.spec import load_sweep

    try:
        s = load_sweep(path).scenario(0)
        packed = compiled.pack([s])
    except Exception:  # noqa: BLE001  (reported by run_sweep, with its own words)
        return
    with compiling("ppc-mav sweep", "offline engine", kernels):
        compiled.run(
            packed,
            steps=0,
            dt=1.0 / s.run.control_rate_hz,
            substeps=s.run.physics_substeps,
            record_every=s.run.record_every,
        )


def _cmd_sweep(args) -> int:
    from .sweep import EngineError, StoreError, run_sweep
    from .sweep.summary import format_summary

    _compile_for_sweep(args.sweep)
    try:
        result = run_sweep(
            args.sweep,
            args.out,
            engine=args.engine,
            scheduler=args.scheduler,
            workers=args.workers,
            fmt=args.format,
            progress=not args.quiet,
            figures=not args.no_figures,
        )
    except (EngineError, StoreError) as exc:
        print(f"ppc-mav sweep: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            "ppc-mav sweep: interrupted; the runs written so far are kept: run the same command again to fly the rest",
            file=sys.stderr,
        )
        return 130
    print(format_summary(result.summary))
    print(
        f"wrote {result.out / result.summary['table']}, summary.json and {len(result.figures)} figures in {result.out}/"
    )
    return 0


def _add_pair_options(p, sim: bool = True, autopilot: bool = True):
    p.add_argument("config", help="scenario TOML file, e.g. configs/paper_case1.toml")
    p.add_argument("--instance", type=int, default=0, help="instance N adds N to every port and to the system id")
    if sim:
        p.add_argument(
            "--speed",
            type=float,
            help="simulated seconds per wall second; 0 = as fast as possible (default: [sitl] speed, 1)",
        )
        p.add_argument("--no-lockstep", action="store_true", help="free-running physics (latency studies)")
        p.add_argument("--duration", type=float, help="stop after this many simulated seconds")
        p.add_argument("--record", help="write the SITL's states and applied commands to this .npz at exit")
    if autopilot:
        p.add_argument(
            "--autostart", choices=("none", "mission", "stabilized"), help="arm and enter this mode at the first state"
        )
        p.add_argument("--log-dir", help="onboard ULog folder (default: [autopilot] log_dir, ./log)")
    if p.prog.split()[-1] in ("autopilot", "sim"):
        p.add_argument(
            "--no-spin", action="store_true", help="block in select instead of busy-polling when running fast"
        )
        p.add_argument("--count", type=int, help="host K vehicles (instances N..N+K-1) in this one process")
    if p.prog.split()[-1] == "sim":
        p.add_argument(
            "--autopilot-hosts",
            type=int,
            help="with --count: the autopilot processes flying the K vehicles, split as ppc-mav sitl splits them "
            "(default: one per core); each one's states go in one datagram a step",
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ppc-mav", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help="fly a scenario offline (one process, no sockets) and analyse it",
        description="Run controller and physics in one process; write metrics.json, "
        "timeseries.npz and the paper's figures to --out.",
    )
    run.add_argument("config", help="scenario TOML file, e.g. configs/paper_case1.toml")
    run.add_argument("--out", help="output folder (default: runs/<scenario name>)")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--engine",
        choices=("auto", "numpy", "compiled"),
        default="auto",
        help="numpy: the reference loop; compiled: the numba loop for the paper's quadrotor "
        "case (the 'fast' extra); auto (default): compiled where it applies",
    )
    run.set_defaults(func=_cmd_run)

    bench = sub.add_parser(
        "bench",
        help="measure step cost per engine, RotorPy's, the batch engines and the SITL pair",
        description="Print the cost of one closed-loop step (controller, observer, physics) "
        "and the real-time factor, for each engine, measured side by side.",
    )
    bench.add_argument("config", nargs="?", default="configs/paper_case1.toml", help="scenario (default: paper Case 1)")
    bench.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per measurement")
    bench.add_argument("--out", help="folder for bench.json")
    bench.add_argument("--no-pair", action="store_true", help="skip lockstep through the SITL pair against the floor")
    bench.add_argument("--no-batch", action="store_true", help="skip the batch engines at N = 1, 64, 1024, 4096")
    bench.add_argument(
        "--smoke", action="store_true", help="every measurement, tiny: checks the benchmarks run, not speed"
    )
    bench.add_argument("--pair-config", default="configs/paper_case1_inverse_law.toml")
    bench.add_argument("--pair-seconds", type=float, default=10.0, help="simulated seconds per pair measurement")
    bench.add_argument(
        "--pair", action="store_true", help="run only the SITL pair against its floor (with --swarm: both)"
    )
    bench.add_argument(
        "--swarm", action="store_true", help="run only the swarm: K = 1, 2, 4, ... vehicles at 1x real time"
    )
    bench.add_argument("--no-swarm", action="store_true", help="skip the swarm")
    bench.add_argument("--swarm-seconds", type=float, default=3.0, help="simulated seconds per swarm flight")
    bench.add_argument("--swarm-max", type=int, default=32, help="largest K the swarm tries")
    bench.add_argument(
        "--swarm-hosts", type=int, help="autopilot processes of the swarm (default: one per core, as ppc-mav sitl)"
    )
    bench.set_defaults(func=_cmd_bench)

    from .demo import FLIGHTS, MISSION_MAX_SPEED

    demo = sub.add_parser(
        "demo",
        help="launch the pair, fly three scenarios, record, analyse",
        description="Launch the SITL pair, fly the paper's Case 1 reference, a step with a wind "
        "gust on the 6-DOF quadrotor, and a takeoff, a four-waypoint mission and a landing on it, "
        "record each with 'ppc-mav log', analyse the logs, and print where the figures and metrics are.",
    )
    demo.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--instance", type=int, default=0, help="vehicle instance (ports)")
    demo.add_argument(
        "--speed",
        type=float,
        default=0.0,
        help=f"pacing; 0 = as fast as possible (default); the mission flight, whose ground client runs "
        f"on the wall clock, at most {MISSION_MAX_SPEED:g}x",
    )
    demo.add_argument(
        "--seconds",
        type=float,
        help="simulated seconds per flight (default: each scenario's duration); the mission flight "
        "flies until it has landed",
    )
    demo.add_argument("--only", choices=[f.name for f in FLIGHTS], help="fly one of the three")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.set_defaults(func=_cmd_demo)

    from .gcs.cli import add_parser as add_gcs_parser
    from .gcs.recorder import add_parser as add_log_parser

    add_gcs_parser(sub)
    add_log_parser(sub)

    from .gcs.watch import add_parser as add_watch_parser

    add_watch_parser(sub)

    an = sub.add_parser(
        "analyze",
        help="metrics and figures from a flight log (.tlog) alone",
        description="Read a .tlog recorded on the vehicle's ground link and write the same "
        "metrics.json and figures as 'ppc-mav run'.",
    )
    an.add_argument("log", help="FLIGHT.tlog (ground link) or FLIGHT.ulg (onboard log, every control step)")
    an.add_argument("--out", required=True, help="output folder")
    an.add_argument(
        "--transient", type=float, default=5.0, help="steady-state window starts this long after arming (s)"
    )
    an.add_argument("--no-figures", action="store_true")
    an.add_argument("--csv", action="store_true", help="FLIGHT.ulg: also every topic as CSV in OUT/tables/")
    an.add_argument("--parquet", action="store_true", help="FLIGHT.ulg: also every topic as Parquet (needs pyarrow)")
    an.set_defaults(func=_cmd_analyze)

    sweep = sub.add_parser(
        "sweep",
        help="fly a Monte Carlo or grid sweep over a scenario's parameters",
        description="Fly every run of a sweep file (docs/sweeps.md) and write one row per run "
        "(parameters and metrics) to --out, with summary.json, figures and a "
        "printed summary. Run again with the same --out to fly only the runs "
        "that are missing.",
    )
    sweep.add_argument("sweep", help="sweep TOML file, e.g. configs/sweep_case1_inertia.toml")
    sweep.add_argument("--out", required=True, help="output folder (created; reused to resume)")
    sweep.add_argument(
        "--engine",
        choices=("embedded", "dask"),
        default="embedded",
        help="embedded (default): local worker processes; dask: an existing Dask cluster "
        "(the 'dask' extra) at --scheduler",
    )
    sweep.add_argument("--scheduler", help="the Dask scheduler's address, e.g. tcp://10.0.0.5:8786")
    sweep.add_argument("--workers", type=int, help="local worker processes (default: one per core; 1: in this process)")
    sweep.add_argument(
        "--format",
        choices=("csv", "parquet"),
        help="table format of a new folder: csv (default) or parquet (needs pyarrow)",
    )
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sweep.set_defaults(func=_cmd_sweep)

    sitl = sub.add_parser(
        "sitl",
        help="launch the autopilot and the SITL as separate processes",
        description="Start the autopilot and the quadrotor SITL (one pair per vehicle), print the "
        "ports, and stop both cleanly on Ctrl-C or SIGTERM.",
    )
    _add_pair_options(sitl)
    sitl.add_argument(
        "--no-spin",
        action="store_true",
        help="both processes block in select instead of busy-polling when running fast",
    )
    sitl.add_argument(
        "--count",
        type=int,
        default=1,
        help="start K vehicles (instances N..N+K-1), sharing one SITL process and a few autopilot processes",
    )
    sitl.add_argument(
        "--autopilot-hosts",
        type=int,
        help="with --count: autopilot processes sharing the K vehicles (default: one per core)",
    )
    sitl.add_argument(
        "--process-per-vehicle",
        action="store_true",
        help="with --count: two processes per vehicle instead of two for the whole swarm",
    )
    sitl.set_defaults(func=_cmd_sitl)

    ap = sub.add_parser("autopilot", help="run the autopilot process alone")
    _add_pair_options(ap, sim=False)
    ap.add_argument(
        "--duration",
        type=float,
        help="stop once the state of this simulated time is answered "
        "(the SITL's --duration: the end of the run, not a lost link)",
    )
    ap.set_defaults(func=_cmd_autopilot)

    sim = sub.add_parser("sim", help="run the SITL physics process alone")
    _add_pair_options(sim, autopilot=False)
    sim.set_defaults(func=_cmd_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .bench_flight import FlightError
    from .config import ConfigError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"ppc-mav: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ppc-mav: interrupted", file=sys.stderr)
        return 130
    except FlightError as exc:  # a benchmark flight that did not run: why, and what its processes said
        print(f"ppc-mav {args.command}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        if "cannot bind" not in str(exc):
            raise
        # a child of `ppc-mav sitl` that lost a race for its port, or `ppc-mav autopilot` / `sim` alone
        print(
            f"ppc-mav {args.command}: {exc}; another pair may be running: stop it, or use --instance N", file=sys.stderr
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
