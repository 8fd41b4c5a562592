"""The onboard logger fed an offline closed loop step by step, as the vehicle feeds it;
``ppc-mav analyze FILE.ulg`` must give the offline run's metrics to rounding."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from ppc_mav.analysis.metrics import compute_metrics
from ppc_mav.autopilot import ctrlparams, modes
from ppc_mav.autopilot import logger as lg
from ppc_mav.cli import main as cli_main
from ppc_mav.config import load_scenario
from ppc_mav.sim.closed_loop import simulate
from ppc_mav.ulog import encoder as ul
from sitl.integrators import zoh_step

ROOT = Path(__file__).resolve().parent.parent
WALL = 1_765_000_000.0  # a fixed wall clock for file names: 2025-12-06 05:46:40 UTC


def _scenario(name: str, seconds: float):
    s = load_scenario(ROOT / "configs" / name)
    return dataclasses.replace(
        s,
        run=dataclasses.replace(
            s.run, duration_s=seconds, record_every=1, transient_s=min(s.run.transient_s, seconds / 2)
        ),
    )


def _params(scenario) -> dict:
    """The vehicle's PPC_* table for this scenario, as the autopilot builds it (ctrlparams)."""
    specs = ctrlparams.ppc_specs(scenario.controller_params)
    return {s.name: (int(s.default) if s.param_type == ctrlparams.INT32 else float(s.default)) for s in specs}


def _toml(name: str) -> str:
    path = ROOT / "configs" / f"{name}.toml"
    return path.read_text() if path.exists() else ""


def fly_with_logger(scenario, root: Path, mode: int = lg.ARMED_TO_DISARM) -> lg.OnboardLogger:
    """The numpy engine's loop (ppc_mav.sim.closed_loop), handing every step's records to the logger."""
    run = scenario.run
    model, plant, ctrl = scenario.make_model(), scenario.make_plant(), scenario.make_controller()
    n, m = model.order, model.width
    dt = 1.0 / run.control_rate_hz
    params = _params(scenario)
    log = lg.OnboardLogger(
        lg.LoggerConfig(root=root, mode=mode, threaded=True),
        n,
        m,
        params,
        defaults=params,
        info={"scenario": run.name},
        wall_utc=lambda: WALL,
        texts={"scenario_toml": _toml(run.name)},
    )
    ref = scenario.reference
    x = np.array(scenario.initial_state, dtype=float)
    state = ctrl.init(0.0, x.reshape(n, m), ref.derivatives(0.0, n))
    log.boot(0.0)
    log.vehicle_status(0.0, modes.MODES["OFFBOARD"])
    log.arming(0.0, True)
    for k in range(run.steps + 1):
        t = k * dt
        xs = x.reshape(n, m)
        r = ref.derivatives(t, n)
        u, state, diag = ctrl.step(state, t, xs, r)
        log.control_step(lg.ControlRecord(t=t, x=xs, yd=r[0], u=u, diag=diag, body_rates=xs[1]))
        if k == 1000:
            log.statustext(t, 4, "half-way warning")
            log.parameter(t, "PPC_K1_R", params["PPC_K1_R"])  # a set to the same value is still a change event
        if k == run.steps:
            break
        x = zoh_step(plant.derivative, t, x, u, dt, run.physics_substeps)
    log.arming(t, False)
    log.shutdown()
    return log


KEYS = (
    "funnel_held",
    "min_funnel_margin",
    "max_abs_u",
    "rms_error_rad",
    "max_abs_error_rad",
    "rms_error_rad_full",
    "max_abs_v",
    "min_funnel_margin_per_axis",
    "input_total_variation_per_s",
    "steps",
    "sim_seconds",
)


def _close(a, b, rel=1e-6):
    if isinstance(a, dict):
        return all(_close(a[k], b[k], rel) for k in a)
    if isinstance(a, bool) or a is None:
        return a == b
    return abs(a - b) <= rel * max(abs(a), abs(b), 1e-300)


@pytest.mark.parametrize("config, seconds", [("paper_case1.toml", 7.0), ("paper_case2.toml", 7.0)])
def test_analyze_of_the_onboard_log_equals_the_offline_run(tmp_path, config, seconds):
    scenario = _scenario(config, seconds)
    log = fly_with_logger(scenario, tmp_path / "log")
    [path] = log.files
    assert path == tmp_path / "log" / "2025-12-06" / "05_46_40.ulg"  # PX4's naming, UTC
    offline = simulate(scenario, engine="numpy")
    want = compute_metrics(offline.timeseries, transient_s=scenario.run.transient_s)

    out = tmp_path / "analysis"
    assert (
        cli_main(
            [
                "analyze",
                str(path),
                "--out",
                str(out),
                "--transient",
                str(scenario.run.transient_s),
                "--no-figures",
                "--csv",
            ]
        )
        == 0
    )
    got = json.loads((out / "metrics.json").read_text())
    for key in KEYS:
        assert _close(want[key], got[key]), (key, want[key], got[key])
    assert got["funnel_held"] == want["funnel_held"]
    assert got["u_bound"] == pytest.approx(want["u_bound"], rel=1e-7) if want["u_bound"] else got["u_bound"] is None
    assert got["samples"] == scenario.run.steps + 1 and got["dropouts"] == 0
    # the tables for pandas: one per topic, every step
    csv = (out / "tables" / "ppc_internals.csv").read_text().splitlines()
    assert len(csv) == scenario.run.steps + 2 and "chi_lower[0]" in csv[0]


def test_pyulog_sees_the_px4_topics_params_and_strings(tmp_path):
    scenario = _scenario("paper_case1.toml", 1.5)
    log = fly_with_logger(scenario, tmp_path / "log")
    ulog = ULog(str(log.files[0]))
    assert not ulog.file_corruption
    names = {d.name for d in ulog.data_list}
    assert names >= {
        "vehicle_attitude",
        "vehicle_angular_velocity",
        "vehicle_attitude_setpoint",
        "vehicle_status",
        "ppc_internals",
    }
    att = ulog.get_dataset("vehicle_attitude").data
    assert len(att["timestamp"]) == 1501 and att["timestamp"][1] - att["timestamp"][0] == 1000  # 1 kHz, us
    q = np.stack([att[f"q[{i}]"] for i in range(4)], axis=1)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    status = ulog.get_dataset("vehicle_status").data
    assert list(status["arming_state"]) == [lg.ARMING_STATE_ARMED, lg.ARMING_STATE_DISARMED]
    assert set(status["nav_state"]) == {14}  # NAVIGATION_STATE_OFFBOARD
    assert ulog.msg_info_dict["sys_name"] == "PX4" and ulog.msg_info_dict["scenario"] == "paper_case1"
    toml = (ROOT / "configs" / "paper_case1.toml").read_text()
    assert len(toml) > 3 * ul.MULTI_PIECE  # several pieces
    assert "".join(ulog.msg_info_multiple_dict["scenario_toml"][0]) == toml
    assert set(_params(scenario)) <= set(ulog.initial_parameters)
    assert [p[1] for p in ulog.changed_parameters] == ["PPC_K1_R"]
    assert [m.message for m in ulog.logged_messages] == ["half-way warning"]
    internals = ulog.get_dataset("ppc_internals").data
    assert internals["y[0]"].dtype == np.float64 and set(internals["active"]) == {1}


def test_sdlog_mode_decides_when_files_open(tmp_path):
    def events(mode):
        log = lg.OnboardLogger(
            lg.LoggerConfig(root=tmp_path / str(mode), mode=mode, threaded=False), 2, 3, {}, wall_utc=lambda: WALL
        )
        log.boot(0.0)
        seen = [log.logging]
        for t, armed in ((1.0, True), (2.0, False), (3.0, True), (4.0, False)):
            log.arming(t, armed)
            seen.append(log.logging)
        log.shutdown()
        return seen, len(log.files)

    assert events(lg.DISABLED) == ([False] * 5, 0)
    assert events(lg.ARMED_TO_DISARM) == ([False, True, False, True, False], 2)  # one file per arming
    assert events(lg.BOOT_TO_DISARM) == ([True, True, False, False, False], 1)
    assert events(lg.BOOT_TO_SHUTDOWN) == ([True] * 5, 1)
    # two files in the same wall second: PX4's name, made unique
    assert sorted(p.name for p in (tmp_path / "0" / "2025-12-06").iterdir()) == ["05_46_40.ulg", "05_46_40_1.ulg"]
    with pytest.raises(ValueError, match="SDLOG_MODE"):
        lg.LoggerConfig(mode=3)


def test_a_full_buffer_drops_samples_and_marks_the_gap(tmp_path):
    # flush_sim_s of one step: each step is handed to the file at once, so each is refused on its own
    log = lg.OnboardLogger(
        lg.LoggerConfig(root=tmp_path, threaded=False, max_buffer_bytes=1 << 20, flush_sim_s=1e-3),
        2,
        3,
        {},
        wall_utc=lambda: WALL,
    )
    log.arming(0.0, True)
    f = log.file
    z = np.zeros(3)
    rec = lambda t: lg.ControlRecord(t=t, x=np.zeros((2, 3)), yd=z, u=z)
    log.control_step(rec(0.0))
    f.max_buffer_bytes = 0  # the disk stops keeping up
    for k in range(1, 40):
        log.control_step(rec(k * 1e-3))
    # the step at t = 0 was still in memory with the one at 1 ms when the file refused them
    assert log.dropped_samples == 40
    f.max_buffer_bytes = 1 << 20
    log.control_step(rec(0.040))
    log.shutdown()
    ulog = ULog(str(log.files[0]))
    assert [d.duration for d in ulog.dropouts] == [40]  # from the first lost sample to the next written
    assert list(ulog.get_dataset("ppc_internals").data["timestamp"]) == [40_000]


def test_analyze_refuses_a_log_without_a_ppc_flight(tmp_path, capsys):
    log = lg.OnboardLogger(
        lg.LoggerConfig(root=tmp_path, mode=lg.BOOT_TO_SHUTDOWN, threaded=False), 2, 3, {}, wall_utc=lambda: WALL
    )
    log.boot(0.0)
    log.shutdown()
    assert cli_main(["analyze", str(log.files[0]), "--out", str(tmp_path / "o")]) == 1
    assert "no ppc_internals samples" in capsys.readouterr().err
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog at all")
    assert cli_main(["analyze", str(bad), "--out", str(tmp_path / "o")]) == 1
    assert "not a ULog" in capsys.readouterr().err


def test_a_fast_lockstep_flight_is_flushed_by_simulated_time_too(tmp_path):
    """At a large speed-up a wall-clock flush alone would let many simulated seconds wait in memory."""
    log = lg.OnboardLogger(
        lg.LoggerConfig(root=tmp_path, flush_interval_s=60.0, flush_sim_s=0.2), 2, 3, {}, wall_utc=lambda: WALL
    )
    log.arming(0.0, True)
    path = log.files[0]
    head = path.stat().st_size
    z = np.zeros(3)
    for k in range(1001):  # 1 simulated s, in a fraction of a wall second
        log.control_step(lg.ControlRecord(t=k * 1e-3, x=np.zeros((2, 3)), yd=z, u=z))
    # the writer may take the kicks' data in more than one write: read until all of it is on
    # disk, or until a deadline far shorter than the 60 s wall-clock flush
    deadline = time.monotonic() + 5.0
    on_disk = [0.0]
    while time.monotonic() < deadline:
        if path.stat().st_size > head:
            on_disk = ULog(str(path)).get_dataset("ppc_internals").data["t_s"]
            if on_disk[-1] > 1.0 - 0.2:
                break
        time.sleep(0.01)
    # what waits in memory is less than flush_sim_s of simulated time, 60 s of wall flush or not
    assert on_disk[-1] > 1.0 - 0.2, on_disk[-1]
    log.shutdown()


def test_pyulog_tools_read_a_logger_file(tmp_path):
    scenario = _scenario("paper_case2.toml", 0.5)
    path = fly_with_logger(scenario, tmp_path / "log").files[0]
    bindir = Path(sys.executable).parent
    info = subprocess.run([bindir / "ulog_info", str(path)], capture_output=True, text=True, check=True).stdout
    assert "ppc_internals" in info and "vehicle_attitude" in info
    params = subprocess.run([bindir / "ulog_params", str(path)], capture_output=True, text=True, check=True).stdout
    assert "PPC_SAT_UB" in params
    subprocess.run([bindir / "ulog2csv", "-o", str(tmp_path / "csv"), str(path)], check=True, capture_output=True)
    assert {p.name.split(path.stem + "_")[1] for p in (tmp_path / "csv").iterdir()} >= {
        "ppc_internals_0.csv",
        "vehicle_attitude_0.csv",
        "vehicle_status_0.csv",
    }


def test_analyze_reads_a_torn_log_and_exports_parquet(tmp_path, capsys):
    import pyarrow.parquet as pq

    scenario = _scenario("paper_case1.toml", 1.0)
    path = fly_with_logger(scenario, tmp_path / "log").files[0]
    whole = path.read_bytes()
    torn = tmp_path / "torn.ulg"
    torn.write_bytes(whole[: len(whole) * 2 // 3 + 17])  # cut inside a message, as a kill -9 leaves it
    out = tmp_path / "a"
    assert cli_main(["analyze", str(torn), "--out", str(out), "--transient", "0.2", "--no-figures", "--parquet"]) == 0
    got = json.loads((out / "metrics.json").read_text())
    assert 0 < got["samples"] < scenario.run.steps + 1
    table = pq.read_table(out / "tables" / "ppc_internals.parquet")
    assert table.num_rows == got["samples"] and table.column("t_s")[0].as_py() == 0.0
    assert "e[2]" in table.column_names


@pytest.mark.bench
def test_bench_logger_cost_against_the_control_step(tmp_path):
    """Cost of one logged control step beside the vehicle's compiled PPC step (best of 7):
    ``python -m pytest -m bench tests/test_onboard_log.py -s``."""
    import timeit

    from ppc_mav.kernels import controller as compiled

    scenario = _scenario("paper_case1_inverse_law.toml", 1.0)
    ctrl = compiled.CompiledPPC(scenario.controller_params, scenario.make_model())
    ctrl.warm_up()
    x = np.array(scenario.initial_state, float).reshape(2, 3)
    r = scenario.reference.derivatives(0.0, 2)
    state = ctrl.init(0.0, x, r)
    u, _, diag = ctrl.step(state, 1e-3, x, r)
    rec = lg.ControlRecord(t=0.0, x=x, yd=r[0], u=u, diag=diag, body_rates=x[1], outputs=np.full(4, 0.5))
    log = lg.OnboardLogger(lg.LoggerConfig(root=tmp_path), 2, 3, _params(scenario), wall_utc=lambda: WALL)
    log.arming(0.0, True)
    n = 2000
    logged = min(timeit.repeat(lambda: log.control_step(rec), number=n, repeat=7)) / n
    cheap = (
        min(timeit.repeat(lambda: log.vehicle_step(0.0, x, r[0], u, diag, x[1], rec.outputs, 0.5), number=n, repeat=7))
        / n
    )
    step = min(timeit.repeat(lambda: ctrl.step(state, 1e-3, x, r), number=n, repeat=7)) / n
    log.shutdown()
    print(
        f"\nlogger.control_step {logged * 1e6:.1f} us, logger.vehicle_step (the vehicle's) {cheap * 1e6:.1f} us; "
        f"compiled PPC step {step * 1e6:.1f} us (the vehicle's logging adds {100 * cheap / step:.0f} % to the "
        "law's own cost); each with its flushes, block encoding and hand-over to the writer thread"
    )


def test_the_vehicles_cheaper_step_writes_the_same_bytes_as_a_control_record(tmp_path, monkeypatch):
    """``vehicle_step`` (a float64 row per step, encoded a block at a time) against
    ``control_step(ControlRecord)`` of the same values: the files are byte-identical, with the
    baseline (no diagnostics) and the PPC law in turn, a change of the number of outputs, a step
    without body rates, and low-rate messages between the steps (each cuts the block)."""
    import types

    clock = [0.0]
    monkeypatch.setattr(lg, "time", types.SimpleNamespace(monotonic=lambda: clock[0]))
    rng = np.random.default_rng(7)
    n, m = 2, 3

    def diag():
        return types.SimpleNamespace(
            lower=rng.normal(size=m),
            upper=rng.normal(size=m),
            z=rng.normal(size=(n, m)),
            delta_hat=rng.normal(size=(n, m)),
            w_norm=rng.normal(size=(n, m)),
            v=rng.normal(size=m),
            gamma=rng.normal(size=m),
        )

    steps = []
    for k in range(1234):
        outputs = rng.uniform(size=4 if k < 700 else 6)
        rates = None if k == 900 else rng.normal(size=3)
        steps.append(
            (
                k * 1e-3,
                rng.normal(size=(n, m)),
                rng.normal(size=m),
                rng.normal(size=m),
                None if 300 <= k < 450 else diag(),
                rates,
                outputs,
                float(rng.uniform()),
            )
        )

    def fly(root, cheap):
        log = lg.OnboardLogger(lg.LoggerConfig(root=root), n, m, {"A": 1.0}, wall_utc=lambda: WALL)
        log.arming(0.0, True)
        for k, (t, x, yd, u, d, rates, outputs, thrust) in enumerate(steps):
            clock[0] = 0.37 * t  # wall-time flushes cut the blocks elsewhere than the simulated ones
            if cheap:
                log.vehicle_step(t, x.copy(), yd.copy(), u.copy(), d, rates, outputs, thrust)
            else:
                log.control_step(
                    lg.ControlRecord(
                        t=t,
                        x=x,
                        yd=yd,
                        u=u,
                        diag=d,
                        body_rates=rates,
                        outputs=outputs,
                        thrust_body=np.array((0.0, 0.0, -thrust)),
                    )
                )
            if k in (17, 333, 1001):
                log.statustext(t, 4, f"text at {k}")
            if k == 512:
                log.parameter(t, "A", 2.0)
            if k == 800:
                log.vehicle_status(t, modes.MODES["AUTO.LOITER"])
        log.arming(steps[-1][0], False)
        [path] = root.glob("*/*.ulg")
        return path.read_bytes()

    old, new = fly(tmp_path / "record", False), fly(tmp_path / "row", True)
    assert len(old) > 500_000 and old == new
    assert not ULog(str(next((tmp_path / "row").glob("*/*.ulg")))).file_corruption


def test_two_vehicles_arming_in_the_same_second_into_one_folder_both_log(tmp_path, monkeypatch):
    """A swarm's vehicles (or two pairs) share a log folder: when another process takes the
    name log_path chose between its look and the exclusive create, the next name is taken;
    the arming never fails on it (it did: FileExistsError ended the autopilot)."""
    first = lg.OnboardLogger(lg.LoggerConfig(root=tmp_path, threaded=False), 2, 3, {}, wall_utc=lambda: WALL)
    second = lg.OnboardLogger(lg.LoggerConfig(root=tmp_path, threaded=False), 2, 3, {}, wall_utc=lambda: WALL)
    chosen = lg.log_path(tmp_path, lg._dt.datetime.fromtimestamp(WALL, tz=lg._dt.UTC))
    real = lg.log_path
    looks = []

    def stale_look(root, utc):  # the first look sees the name free, as the other process had not created it yet
        looks.append(1)
        return chosen if len(looks) == 1 else real(root, utc)

    first.arming(1.0, True)
    monkeypatch.setattr(lg, "log_path", stale_look)
    second.arming(1.0, True)
    assert first.logging and second.logging and second.open_error is None
    assert [p.name for p in first.files + second.files] == ["05_46_40.ulg", "05_46_40_1.ulg"]
    first.shutdown()
    second.shutdown()


def test_a_log_folder_that_cannot_be_made_is_said_and_the_arming_stands(tmp_path):
    (tmp_path / "log").write_text("a file where the log folder should be")
    log = lg.OnboardLogger(lg.LoggerConfig(root=tmp_path / "log", threaded=False), 2, 3, {}, wall_utc=lambda: WALL)
    log.arming(1.0, True)
    assert log.armed and not log.logging and log.files == []
    assert log.open_error.startswith(f"logger: cannot open {tmp_path / 'log'}")


def test_every_mode_the_vehicle_flies_has_its_px4_nav_state():
    """vehicle_status.nav_state names each of the vehicle's modes by PX4's NAVIGATION_STATE_*
    (VehicleStatus.msg), so Flight Review does not read a takeoff or a landing as MANUAL (0)."""
    from ppc_mav.autopilot import modes
    from ppc_mav.autopilot.logger import NAV_STATE

    px4 = {"STABILIZED": 15, "OFFBOARD": 14, "AUTO.LOITER": 4, "AUTO.MISSION": 3, "ALTCTL": 1, "POSCTL": 2}
    px4 |= {"AUTO.RTL": 5, "AUTO.TAKEOFF": 17, "AUTO.LAND": 18}
    assert {name: NAV_STATE.get(custom) for name, custom in modes.MODES.items()} == px4
