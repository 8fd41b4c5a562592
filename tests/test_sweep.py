"""Sweeps: the file format, determinism, resuming, the engines, the command.

Every sweep here flies 1 s runs of the paper's attitude case (a few hundred
milliseconds each in the compiled engine), so the whole file stays short.
Expectations about the flights come from the physics (control authority
against a disturbance), not from reading back what the sweep wrote.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ppc_mav import cli
from ppc_mav.config import ConfigError
from ppc_mav.sweep import engines, load_sweep, read_rows, run_sweep

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
CASE1 = CONFIGS / "paper_case1_inverse_law.toml"
CASE2 = CONFIGS / "paper_case2.toml"

SHORT = """
[sweep.overrides]
"run.duration_s" = 1.0
"run.transient_s" = 0.5
"""

#: 6 samples x 2 grid points = 12 runs: plant inertia per axis, a grid on the
#: model's yaw gain, and the initial roll.
SMALL = f'''
[sweep]
base = "{CASE1}"
samples = 6
seed = 7
chunk = {{chunk}}
{SHORT}
[[sweep.param]]
key = "plant.params.inertia_kg_m2"
name = "plant_inertia"
scale = {{{{ uniform = [[0.8, 0.8, 0.8], [1.2, 1.2, 1.2]] }}}}

[[sweep.param]]
key = "controller.ppc.gains[0][2]"
name = "k1_yaw"
value = {{{{ grid = [50.0, 64.0] }}}}

[[sweep.param]]
key = "plant.initial_state[0]"
name = "roll0"
add = {{{{ normal = [0.0, 1.0] }}}}
'''


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def small(tmp_path: Path, chunk: int = 4, seed: int = 7, name: str = "sweep.toml") -> Path:
    return write(tmp_path, SMALL.format(chunk=chunk).replace("seed = 7", f"seed = {seed}"), name)


def rows(out: Path) -> list[dict]:
    return list(read_rows(out))


def numbers(rows_: list[dict]) -> list[dict]:
    """Rows without the one column that names the simulation engine."""
    return [{k: v for k, v in r.items() if k != "engine"} for r in rows_]


@pytest.fixture
def counted(monkeypatch):
    """The runs each chunk flew, counted where the engine calls the chunk function."""
    flown = []
    real = engines.fly_chunk

    def fly(plan, runs, numba_threads=1):
        flown.extend(runs)
        return real(plan, runs, numba_threads)

    monkeypatch.setattr(engines, "fly_chunk", fly)
    return flown


# ------------------------------------------------------------ the file format
BAD = [
    # (id, the sweep file after its [sweep] base line, the key the message must name)
    ("unknown-top-table", "[sweeps]\nx = 1\n", "sweeps"),
    ("unknown-sweep-key", "samplez = 3\n", "sweep.samplez"),
    (
        "unknown-param-key",
        '[[sweep.param]]\nkey = "run.duration_s"\nvalue = { grid = [1.0] }\nunit = "s"\n',
        "sweep.param[0].unit",
    ),
    (
        "unknown-distribution",
        '[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nscale = { unifrom = [0.9, 1.1] }\n',
        "sweep.param[0].scale.unifrom",
    ),
    (
        "two-ops",
        (
            '[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nscale = { uniform = [0.9, 1.1] }\n'
            "add = { uniform = [0.0, 0.1] }\n"
        ),
        "sweep.param[0]",
    ),
    (
        "no-such-key-to-scale",
        '[[sweep.param]]\nkey = "vehicle.params.inertia"\nscale = { uniform = [0.9, 1.1] }\n',
        "sweep.param[0].key",
    ),
    (
        "index-out-of-range",
        '[[sweep.param]]\nkey = "plant.initial_state[6]"\nadd = { uniform = [0.0, 0.1] }\n',
        "sweep.param[0].key",
    ),
    (
        "scale-a-string",
        '[[sweep.param]]\nkey = "controller.ppc.law"\nscale = { uniform = [0.9, 1.1] }\n',
        "sweep.param[0].key",
    ),
    (
        "low-above-high",
        '[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nscale = { uniform = [1.1, 0.9] }\n',
        "sweep.param[0].scale.uniform",
    ),
    (
        "wrong-shape",
        '[[sweep.param]]\nkey = "vehicle.params.inertia_kg_m2"\nscale = { uniform = [[0.9, 0.9], [1.1, 1.1]] }\n',
        "sweep.param[0].scale.uniform",
    ),
    (
        "mixed-grid",
        '[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nvalue = { grid = [0.3, "a"] }\n',
        "sweep.param[0].value.grid",
    ),
    (
        "samples-without-randomness",
        ('samples = 4\n[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nvalue = { grid = [0.3, 0.4] }\n'),
        "sweep.samples",
    ),
    (
        "same-column-twice",
        (
            '[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nscale = { uniform = [0.9, 1.1] }\n'
            '[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nadd = { uniform = [0.0, 0.1] }\n'
        ),
        "sweep.param[1].name",
    ),
    (
        "metric-name",
        (
            '[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\nname = "rms_error_rad.roll"\n'
            "scale = { uniform = [0.9, 1.1] }\n"
        ),
        "sweep.param[0].name",
    ),
]


@pytest.mark.parametrize("extra, dotted", [pytest.param(e, d, id=i) for i, e, d in BAD])
def test_bad_sweep_file_names_file_and_key(tmp_path, extra, dotted):
    path = write(tmp_path, f'[sweep]\nbase = "{CASE1}"\n' + extra)
    with pytest.raises(ConfigError) as info:
        load_sweep(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: [{dotted}]"), msg
    assert "\n" not in msg


def test_missing_base_names_the_base_key(tmp_path):
    path = write(tmp_path, '[sweep]\nbase = "nowhere.toml"\n')
    with pytest.raises(ConfigError, match=re.escape(f"{path}: [sweep.base]") + ".*no such file"):
        load_sweep(path)


def test_an_override_is_checked_by_the_scenario_loader(tmp_path):
    path = write(tmp_path, f'[sweep]\nbase = "{CASE1}"\n[sweep.overrides]\n"run.duraton_s" = 1.0\n')
    with pytest.raises(ConfigError) as info:
        load_sweep(path)
    msg = str(info.value)
    assert str(CASE1) in msg and str(path) in msg and "[run.duraton_s]" in msg, msg


def test_a_sampled_value_is_checked_by_the_scenario_loader(tmp_path):
    """A drawn inertia below zero is caught at load (run 0), naming the scenario key."""
    path = write(
        tmp_path,
        f'[sweep]\nbase = "{CASE1}"\n{SHORT}[[sweep.param]]\n'
        'key = "plant.params.inertia_kg_m2"\nscale = { uniform = [-2.0, -1.0] }\n',
    )
    with pytest.raises(ConfigError, match=r"\(run 0 of .*\): \[plant\.params\.inertia_kg_m2\]"):
        load_sweep(path)


def test_runs_are_sample_major_and_grids_share_the_random_draws(tmp_path):
    plan = load_sweep(small(tmp_path))
    assert (plan.samples, plan.grid_size, plan.total) == (6, 2, 12)
    cells = [plan.cells(i) for i in range(plan.total)]
    assert [c["k1_yaw"] for c in cells] == [50.0, 64.0] * 6
    for s in range(6):  # both grid points of a sample see the same random draws
        a, b = cells[2 * s], cells[2 * s + 1]
        assert {k: v for k, v in a.items() if k != "k1_yaw"} == {k: v for k, v in b.items() if k != "k1_yaw"}
    factors = np.array([[c[f"plant_inertia[{j}]"] for j in range(3)] for c in cells[::2]])
    assert np.all((factors >= 0.8) & (factors <= 1.2))
    assert len(np.unique(factors)) == factors.size  # each axis is drawn on its own


def test_plant_params_start_from_the_vehicle_and_the_model_stays_nominal(tmp_path):
    """The base has no [plant.params]: a factor on the plant's inertia applies to
    the vehicle's value, and the controller keeps the nominal model."""
    plan = load_sweep(small(tmp_path))
    nominal = (7.78e-3, 7.78e-3, 1.44e-2)
    for run in (0, 5):
        s = plan.scenario(run)
        c = plan.cells(run)
        assert s.nominal_params.inertia_kg_m2 == nominal
        np.testing.assert_allclose(
            s.plant_params.inertia_kg_m2, [nominal[j] * c[f"plant_inertia[{j}]"] for j in range(3)], rtol=1e-15
        )
        assert s.initial_state[0] == 4.5 + c["roll0"]
        assert s.controller_params.gains[0][2] == c["k1_yaw"]


def test_a_key_left_to_its_default_can_be_scaled(tmp_path):
    """Omega is a class default when the base leaves it out; the plant then inherits the scaled model value."""
    text = CASE1.read_text()
    base = tmp_path / "base.toml"
    base.write_text(re.sub(r"(?m)^rotor_speed_sum_rad_s = .*$", "", text))
    path = write(
        tmp_path,
        f'[sweep]\nbase = "base.toml"\n{SHORT}[[sweep.param]]\n'
        'key = "vehicle.params.rotor_speed_sum_rad_s"\nadd = { grid = [0.5, 2.0] }\n',
    )
    plan = load_sweep(path)
    assert [plan.scenario(i).nominal_params.rotor_speed_sum_rad_s for i in (0, 1)] == [0.5, 2.0]
    assert [plan.scenario(i).plant_params.rotor_speed_sum_rad_s for i in (0, 1)] == [0.5, 2.0]


def test_choice_of_strings_and_loguniform(tmp_path):
    path = write(
        tmp_path,
        f'[sweep]\nbase = "{CASE1}"\nsamples = 20\n{SHORT}'
        '[[sweep.param]]\nkey = "controller.ppc.law"\nvalue = { choice = ["projection", "inverse"] }\n'
        '[[sweep.param]]\nkey = "controller.ppc.observer.learning_rate"\nname = "gamma"\n'
        "scale = { loguniform = [0.1, 10.0] }\n",
    )
    plan = load_sweep(path)
    laws = {plan.scenario(i).controller_params.law for i in range(plan.total)}
    assert laws == {"projection", "inverse"}
    g = np.array([plan.cells(i)["gamma"] for i in range(plan.total)])
    assert np.all((g >= 0.1) & (g <= 10.0)) and g.min() < 1.0 < g.max()


def test_a_grid_of_strings_is_flown_and_summarised_by_value(tmp_path):
    path = write(
        tmp_path,
        f'[sweep]\nbase = "{CASE1}"\n{SHORT}'
        '[[sweep.param]]\nkey = "controller.ppc.law"\nvalue = { grid = ["projection", "inverse"] }\n',
    )
    result = run_sweep(path, tmp_path / "out", workers=1, progress=False)
    assert [r["controller.ppc.law"] for r in rows(tmp_path / "out")] == ["projection", "inverse"]
    table = result.summary["held_vs_param"]["controller.ppc.law"]
    assert table["values"] == ["projection", "inverse"] and table["runs"] == [1, 1]
    assert (tmp_path / "out" / "held_vs_controller.ppc.law.png").exists()


def test_draws_depend_only_on_seed_and_run(tmp_path):
    a = load_sweep(small(tmp_path, chunk=4, name="a.toml"))
    b = load_sweep(small(tmp_path, chunk=1, name="b.toml"))
    c = load_sweep(small(tmp_path, seed=8, name="c.toml"))
    assert [a.cells(i) for i in range(12)] == [b.cells(i) for i in reversed(range(12))][::-1]
    assert a.cells(3) != c.cells(3)
    assert a.cells(3)["k1_yaw"] == c.cells(3)["k1_yaw"]  # grids do not depend on the seed


# ------------------------------------------------------------ flying sweeps
def test_same_rows_whatever_the_chunking_and_worker_count(tmp_path):
    one = run_sweep(small(tmp_path, chunk=12, name="a.toml"), tmp_path / "a", workers=1, progress=False, figures=False)
    two = run_sweep(small(tmp_path, chunk=3, name="b.toml"), tmp_path / "b", workers=2, progress=False, figures=False)
    assert one.flown == two.flown == 12
    ra, rb = rows(tmp_path / "a"), rows(tmp_path / "b")
    assert [r["run"] for r in ra] == list(range(12))
    assert ra == rb
    assert {r["engine"] for r in ra} == {"compiled"}
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()
    other = run_sweep(small(tmp_path, seed=8, name="c.toml"), tmp_path / "c", workers=1, progress=False, figures=False)
    assert other.flown == 12
    rc = rows(tmp_path / "c")
    assert [r["plant_inertia[0]"] for r in rc] != [r["plant_inertia[0]"] for r in ra]


def test_a_disturbance_beyond_the_control_authority_breaks_the_funnel(tmp_path):
    """Case 2 saturates |u| at 0.3: the most roll acceleration the controller has
    is l u_b / Ix = 0.33 * 0.3 / 7.78e-3 = 12.7 rad/s^2. A disturbance of
    -100 rad/s^2 on roll (cos(t/60) ~ 1 over the run) leaves at least 87 rad/s^2
    unopposed, so from 4.5 rad at rest e <= 4.5 - 43.6 t^2 meets the lower bound
    -rho(t) = -(7.5 exp(-0.9 t) + 0.5) before t = 0.5 s. The paper's own amplitudes
    (|d| <= 0.4) do not cross the bound in that second."""
    path = write(
        tmp_path,
        f'[sweep]\nbase = "{CASE2}"\n{SHORT}[[sweep.param]]\n'
        'key = "plant.disturbance_params.amplitude[0]"\nname = "d_roll"\n'
        "value = { grid = [-0.1, -100.0] }\n",
    )
    run_sweep(path, tmp_path / "out", workers=1, progress=False, figures=False)
    paper, strong = rows(tmp_path / "out")
    assert (paper["d_roll"], strong["d_roll"]) == (-0.1, -100.0)
    assert paper["funnel_held"] is True
    assert strong["funnel_held"] is False
    t = np.linspace(0.0, 1.0, 100001)
    crossing = t[np.argmax(4.5 - 0.5 * (100.0 - 0.33 * 0.3 / 7.78e-3) * t**2 <= -(7.5 * np.exp(-0.9 * t) + 0.5))]
    assert 0.0 < strong["first_violation_s"] <= crossing + 1e-3, (strong["first_violation_s"], crossing)
    assert strong["saturation_fraction"] > 0.5


def test_a_diverging_member_is_reported_as_failed(tmp_path):
    """k2 = 6e5 1/s at a 1 kHz loop: the sampled z2 loop has a pole near
    1 - k2 dt = -599, far outside the unit circle, so that run blows up within
    the first tenth of a second; k2 = 600 gives 0.4 and flies. The sweep's row and summary
    must both call the first failed and diverged, and the held fraction of its
    bin must be 0."""
    path = write(
        tmp_path,
        f'[sweep]\nbase = "{CASE1}"\n{SHORT}[[sweep.param]]\n'
        'key = "controller.ppc.gains[1][0]"\nname = "k2_roll"\n'
        "value = { grid = [600.0, 6e5] }\n",
    )
    result = run_sweep(path, tmp_path / "out", workers=1, progress=False, figures=False)
    calm, wild = rows(tmp_path / "out")
    assert calm["diverged"] is False and calm["funnel_held"] is True and calm["diverged_at_s"] is None
    assert wild["diverged"] is True and wild["funnel_held"] is False and 0.0 < wild["diverged_at_s"] < 0.1
    s = result.summary
    assert (s["funnel_held"], s["diverged"]) == (1, 1)
    assert s["held_vs_param"]["k2_roll"]["held_fraction"] == [1.0, 0.0]
    assert s["worst_run"]["run"] == 1 and s["worst_run"]["diverged_at_s"] == wild["diverged_at_s"]


def test_the_summary_never_counts_a_diverged_row_as_held():
    """A row whose recorded part held (a table written before the flag, or
    any producer that forgot it) but that carries a divergence time is not
    held, and its margin does not enter the quantiles."""
    from types import SimpleNamespace

    from ppc_mav.sweep.summary import summarise

    table = [
        {"run": 0, "funnel_held": True, "min_funnel_margin": 0.4, "first_violation_s": None, "diverged_at_s": None},
        {"run": 1, "funnel_held": True, "min_funnel_margin": 0.9, "first_violation_s": None, "diverged_at_s": 2.5},
    ]

    class Store:  # in memory: only the streaming interface summarise reads
        def rows(self, columns):
            return ({c: r[c] for c in columns} for r in table)

    plan = SimpleNamespace(name="fake", total=2, params=[], param_columns=[])
    s = summarise(Store(), plan)
    assert (s["funnel_held"], s["diverged"], s["held_fraction"]) == (0 + 1, 1, 0.5)
    assert s["min_funnel_margin"]["max"] == 0.4
    assert s["worst_run"]["run"] == 1


def test_resume_flies_only_the_missing_runs(tmp_path, counted):
    path = small(tmp_path, chunk=4)
    clean = run_sweep(path, tmp_path / "clean", workers=1, progress=False, figures=False)
    assert sorted(counted) == list(range(12)) and clean.flown == 12
    reference = (tmp_path / "clean" / "runs.csv").read_bytes()

    out = tmp_path / "killed"
    shutil.copytree(tmp_path / "clean", out)
    lines = reference.decode().splitlines(keepends=True)  # header, then runs 0..11
    torn = lines[10][: len(lines[10]) // 2]  # run 9 cut mid-row, as a kill mid-write leaves it
    (out / "runs.csv").write_text("".join(lines[:3] + lines[4:10]) + torn)  # and run 2 lost
    counted.clear()
    again = run_sweep(path, out, workers=1, progress=False, figures=False)
    assert sorted(counted) == [2, 9, 10, 11]
    assert (again.flown, again.done_before) == (4, 8)
    assert (out / "runs.csv").read_bytes() == reference  # in run order, as a clean run writes it

    counted.clear()
    done = run_sweep(path, out, workers=1, progress=False, figures=False)
    assert counted == [] and done.flown == 0 and done.summary["runs_done"] == 12
    assert (out / "runs.csv").read_bytes() == reference


def test_resume_after_an_interrupt_with_parquet(tmp_path, monkeypatch):
    pytest.importorskip("pyarrow")
    path = small(tmp_path, chunk=4)
    run_sweep(path, tmp_path / "csv", workers=1, progress=False, figures=False)
    real = engines.fly_chunk
    calls = []

    def interrupted(plan, runs, numba_threads=1):
        calls.append(list(runs))
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(plan, runs, numba_threads)

    monkeypatch.setattr(engines, "fly_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(path, tmp_path / "pq", workers=1, fmt="parquet", progress=False, figures=False)
    assert not (tmp_path / "pq" / "runs.parquet").exists()
    calls.clear()
    again = run_sweep(path, tmp_path / "pq", workers=1, progress=False, figures=False)  # keeps its format
    assert calls == [[8, 9, 10, 11]] and again.flown == 4
    assert (tmp_path / "pq" / "runs.parquet").exists() and not (tmp_path / "pq" / "runs.parts").exists()
    assert rows(tmp_path / "pq") == rows(tmp_path / "csv")


def test_an_invalid_draw_mid_sweep_stops_it_naming_run_and_key(tmp_path, capsys):
    """A negative arm length cannot be flown: the sweep stops at the first run
    that draws one, says which, and keeps the chunks before it."""
    path = write(
        tmp_path,
        f'[sweep]\nbase = "{CASE1}"\nsamples = 8\nseed = 1\nchunk = 2\n{SHORT}'
        '[[sweep.param]]\nkey = "plant.params.arm_length_m"\nname = "arm"\n'
        "scale = { uniform = [-0.5, 1.5] }\n",
    )
    plan = load_sweep(path)
    bad = next(i for i in range(plan.total) if plan.cells(i)["arm"] <= 0.0)
    assert bad >= 2, "the test needs a whole valid chunk before the bad run"
    code = cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0, err
    assert f"(run {bad} of {path})" in err and "[plant.params.arm_length_m]" in err, err
    assert [r["run"] for r in rows(tmp_path / "out")] == list(range(bad - bad % 2))


def test_a_changed_sweep_is_not_mixed_into_an_old_folder(tmp_path):
    path = small(tmp_path)
    run_sweep(path, tmp_path / "out", workers=1, progress=False, figures=False)
    path.write_text(path.read_text().replace("seed = 7", "seed = 9"))
    with pytest.raises(ConfigError, match="different sweep"):
        run_sweep(path, tmp_path / "out", workers=1, progress=False, figures=False)
    path.write_text(path.read_text().replace("seed = 9", "seed = 7") + "# a comment changes nothing\n")
    assert run_sweep(path, tmp_path / "out", workers=1, progress=False, figures=False).flown == 0
    with pytest.raises(ConfigError, match="csv table"):
        run_sweep(path, tmp_path / "out", workers=1, fmt="parquet", progress=False, figures=False)


def test_dask_engine_gives_the_embedded_rows(tmp_path):
    distributed = pytest.importorskip("distributed")
    path = small(tmp_path, chunk=3)
    run_sweep(path, tmp_path / "embedded", workers=1, progress=False, figures=False)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        code = cli.main(
            [
                "sweep",
                str(path),
                "--out",
                str(tmp_path / "dask"),
                "--engine",
                "dask",
                "--scheduler",
                cluster.scheduler_address,
                "--quiet",
                "--no-figures",
            ]
        )
    assert code == 0
    assert json.loads((tmp_path / "dask" / "summary.json").read_text())["engine"].startswith("dask at tcp://127.0.0.1:")
    assert rows(tmp_path / "dask") == rows(tmp_path / "embedded")


def test_dask_engine_without_a_scheduler(tmp_path, capsys):
    code = cli.main(["sweep", str(small(tmp_path)), "--out", str(tmp_path / "o"), "--engine", "dask", "--quiet"])
    assert code == 1 and "--scheduler" in capsys.readouterr().err


# ------------------------------------------------------------ the command
def test_cli_end_to_end(tmp_path):
    path = small(tmp_path, chunk=3)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "ppc_mav.cli", "sweep", str(path), "--out", str(out), "--quiet"],
        check=False,
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "funnel held:" in proc.stdout and "min funnel margin:" in proc.stdout and "worst run" in proc.stdout
    assert "12/12 runs (12 flown now" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    table = rows(out)
    assert summary["runs_done"] == len(table) == 12
    assert summary["funnel_held"] == sum(r["funnel_held"] for r in table)
    margins = sorted(r["min_funnel_margin"] for r in table)
    assert summary["min_funnel_margin"]["min"] == margins[0]
    assert summary["worst_run"]["min_funnel_margin"] == margins[0]
    k1 = summary["held_vs_param"]["k1_yaw"]
    assert k1["values"] == [50.0, 64.0] and k1["runs"] == [6, 6]
    for name in ("held_vs_plant_inertia.png", "held_vs_k1_yaw.png", "held_vs_roll0.png", "margin_hist.png"):
        assert (out / name).stat().st_size > 1000, name


def test_cli_bad_sweep_file_exits_2_with_the_key(tmp_path):
    path = write(
        tmp_path,
        f'[sweep]\nbase = "{CASE1}"\n[[sweep.param]]\nkey = "vehicle.params.arm_length_m"\n'
        "scale = { gaussian = [1.0, 0.1] }\n",
    )
    proc = subprocess.run(
        [sys.executable, "-m", "ppc_mav.cli", "sweep", str(path), "--out", str(tmp_path / "o")],
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert err.count("\n") == 0 and str(path) in err and "[sweep.param[0].scale.gaussian]" in err, err
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


def test_the_example_sweep_file_loads():
    plan = load_sweep(CONFIGS / "sweep_case1_inertia.toml")
    assert plan.total == 256
    s = plan.scenario(0)
    assert s.nominal_params.inertia_kg_m2 == (7.78e-3, 7.78e-3, 1.44e-2)
    assert s.plant_params.inertia_kg_m2 != s.nominal_params.inertia_kg_m2
