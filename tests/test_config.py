"""Tests of the strict TOML scenario loader and the ``ppc-mav run`` error path.

The paper configs must hold the values printed in Sec. 5. Every broken variant
is made from the text of ``configs/paper_case1.toml`` with one edit and must
raise :class:`ppc_mav.config.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from ppc_mav import cli
from ppc_mav.config import ConfigError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
CASE1 = ROOT / "configs" / "paper_case1.toml"
CASE2 = ROOT / "configs" / "paper_case2.toml"
BASE = CASE1.read_text()


# -------------------------------------------------------------- paper values
@pytest.mark.parametrize("path", [CASE1, CASE2], ids=["case1", "case2"])
def test_paper_configs_hold_the_printed_values(path):
    s = load_scenario(path)
    p = s.controller_params
    assert s.controller_kind == "ppc"
    assert s.vehicle_model == "paper_attitude"
    # Sec. 5: k1 = diag(60, 42.5, 64), k2 = diag(600, 595, 420)
    assert p.gains == ((60.0, 42.5, 64.0), (600.0, 595.0, 420.0))
    # rho_10 = rho_20 = 8, rho_30 = 10, rho_inf = 0.5, l = 0.9, sigma_ij = 1
    perf = s.performance
    assert perf.rho0 == (8.0, 8.0, 10.0)
    assert perf.rho_inf == (0.5, 0.5, 0.5)
    assert perf.decay_per_s == (0.9, 0.9, 0.9)
    assert perf.sigma_lower == perf.sigma_upper == (1.0, 1.0, 1.0)
    assert p.performance == perf
    # nu_i = 1, k0 = diag(0.01, 0.01, 0.1), a = 9, b = 11,
    # kappa = (0.1, 0.1, 0.05), Gamma = (180, 80, 150)
    o = p.observer
    assert o.nu == (1.0, 1.0, 1.0)
    assert o.k0 == (0.01, 0.01, 0.1)
    assert (o.power_num, o.power_den) == (9, 11)
    assert o.alpha == pytest.approx(9.0 / 11.0)
    assert o.sigma_mod == (0.1, 0.1, 0.05)
    assert o.learning_rate == (180.0, 80.0, 150.0)
    assert o.tanh_width == pytest.approx(1.0 / (1.0 + 0.9**2), rel=1e-12)  # NOTES 5 reading
    assert o.observed == (False, True)
    # I = (7.78e-3, 7.78e-3, 1.44e-2), l = 0.33, Jr = 6e-3
    v = s.nominal_params
    assert v.inertia_kg_m2 == (7.78e-3, 7.78e-3, 1.44e-2)
    assert v.arm_length_m == 0.33
    assert v.rotor_inertia_kg_m2 == 6e-3
    assert s.plant_params == v  # no parametric mismatch in the paper's setting
    # x1 = (4.5, 4.5, 9), x2 = 0
    assert s.initial_state == (4.5, 4.5, 9.0, 0.0, 0.0, 0.0)
    # d21 = -0.1 cos(t/60), d22 = 0.05 sin(t/60), d23 = -0.4 cos(t/50)
    assert s.disturbance.amplitude == (-0.1, 0.05, -0.4)
    assert s.disturbance.frequency_rad_s == pytest.approx((1 / 60, 1 / 60, 1 / 50), rel=1e-15)


def test_case1_has_no_saturation_and_case2_has_u_b_03():
    s1, s2 = load_scenario(CASE1), load_scenario(CASE2)
    assert s1.controller_params.saturation.enabled is False
    sat = s2.controller_params.saturation
    assert sat.enabled is True
    assert sat.bound == 0.3
    assert sat.gamma_in_error is True
    assert s1.source == str(CASE1) and s2.source == str(CASE2)


# ------------------------------------------------------------- bad configs
def names_key(message: str, dotted: str) -> bool:
    """The message names ``dotted`` as the loader writes keys,
    ``[performance.rho_0]``; a key that is only a prefix of the one named
    (``run.duration`` in ``run.duration_s``) does not count."""
    end = r"(?![A-Za-z0-9_])"
    return re.search(r"(?<![A-Za-z0-9_.])" + re.escape(dotted) + end, message) is not None


def write_variant(tmp_path: Path, old: str, new: str, name: str = "bad.toml") -> Path:
    assert BASE.count(old) == 1, f"edit anchor not unique in paper_case1.toml: {old!r}"
    path = tmp_path / name
    path.write_text(BASE.replace(old, new))
    return path


GAINS = "gains = [[60.0, 42.5, 64.0], [600.0, 595.0, 420.0]]"
PERF = "rho0 = [8.0, 8.0, 10.0]\nrho_inf = [0.5, 0.5, 0.5]\ndecay_per_s = [0.9, 0.9, 0.9]\n"

BAD = [
    # (id, old text, new text, dotted key the message must name)
    ("unknown-key-rho_0", "rho0 = [8.0, 8.0, 10.0]", "rho_0 = [8.0, 8.0, 10.0]", "performance.rho_0"),
    (
        "unknown-key-nested",
        "learning_rate = [180.0",
        "learning_rates = [180.0",
        "controller.ppc.observer.learning_rates",
    ),
    ("unknown-table", "[controller]\nkind", "[controler]\nkind = 1\n\n[controller]\nkind", "controler"),
    (
        "unknown-plant-key",
        'disturbance = "paper"',
        'disturbance = "paper"\ndisturbances = "paper"',
        "plant.disturbances",
    ),
    ("missing-required-key", "duration_s = 30.0 ", "", "run.duration_s"),
    ("string-for-number", "arm_length_m = 0.33", 'arm_length_m = "0.33"', "vehicle.params.arm_length_m"),
    ("string-in-vector", "decay_per_s = [0.9, 0.9, 0.9]", 'decay_per_s = [0.9, "0.9", 0.9]', "performance.decay_per_s"),
    ("bool-for-number", "duration_s = 30.0", "duration_s = true", "run.duration_s"),
    ("bool-in-vector", "nu = [1.0, 1.0, 1.0]", "nu = [1.0, true, 1.0]", "controller.ppc.observer.nu"),
    ("number-for-bool", "enabled = false", "enabled = 0", "controller.ppc.saturation.enabled"),
    ("gain-zero", GAINS, "gains = [[60.0, 0.0, 64.0], [600.0, 595.0, 420.0]]", "controller.ppc.gains"),
    ("gain-negative", GAINS, "gains = [[60.0, 42.5, 64.0], [600.0, -595.0, 420.0]]", "controller.ppc.gains"),
    ("gain-inf", GAINS, "gains = [[60.0, inf, 64.0], [600.0, 595.0, 420.0]]", "controller.ppc.gains"),
    ("gain-nan", GAINS, "gains = [[60.0, nan, 64.0], [600.0, 595.0, 420.0]]", "controller.ppc.gains"),
    ("rho0-inf", "rho0 = [8.0, 8.0, 10.0]", "rho0 = [8.0, inf, 10.0]", "performance.rho0"),
    (
        "negative-inertia",
        "inertia_kg_m2 = [7.78e-3, 7.78e-3, 1.44e-2]",
        "inertia_kg_m2 = [7.78e-3, -7.78e-3, 1.44e-2]",
        "vehicle.params.inertia_kg_m2",
    ),
    ("even-power_num", "power_num = 9 ", "power_num = 8 ", "controller.ppc.observer.power_num"),
    ("rho_inf-above-rho0", "rho_inf = [0.5, 0.5, 0.5]", "rho_inf = [0.5, 9.0, 0.5]", "performance.rho_inf"),
    (
        "initial-error-outside-bound",
        "initial_state = [4.5, 4.5, 9.0,",
        "initial_state = [9.0, 4.5, 9.0,",
        "plant.initial_state",
    ),
    ("channels-k0", "k0 = [0.01, 0.01, 0.1]", "k0 = [0.01, 0.01]", "controller.ppc.observer.k0"),
    # the first per-channel key short: it is named, not the next one compared with it
    ("channels-rho0", "rho0 = [8.0, 8.0, 10.0]", "rho0 = [8.0, 8.0]", "performance.rho0"),
    (
        "channels-decay",
        "decay_per_s = [0.9, 0.9, 0.9]",
        "decay_per_s = [0.9, 0.9, 0.9, 0.9]",
        "performance.decay_per_s",
    ),
    ("channels-gain-row", GAINS, "gains = [[60.0, 42.5], [600.0, 595.0, 420.0]]", "controller.ppc.gains"),
    (
        "channels-initial-state",
        "initial_state = [4.5, 4.5, 9.0, 0.0, 0.0, 0.0]",
        "initial_state = [4.5, 4.5, 9.0, 0.0, 0.0]",
        "plant.initial_state",
    ),
    (
        "channels-reference",
        "amplitude = [[0.25], [0.25], [1.0, 0.5]]\nfrequency_rad_s = [[1.0], [1.0], [1.0, 1.4285714285714286]]",
        "amplitude = [[0.25], [0.25]]\nfrequency_rad_s = [[1.0], [1.0]]",
        "reference.params",
    ),
    (
        "channels-disturbance",
        "amplitude = [-0.1, 0.05, -0.4]\nfrequency_rad_s = [0.016666666666666666, 0.016666666666666666, 0.02]",
        "amplitude = [-0.1, 0.05]\nfrequency_rad_s = [0.016666666666666666, 0.016666666666666666]",
        "plant.disturbance_params",
    ),
    ("unknown-disturbance", 'disturbance = "paper"', 'disturbance = "papr"', "plant.disturbance"),
    ("unknown-reference", 'kind = "sum_of_sines"', 'kind = "sum_of_sine"', "reference.kind"),
    ("unknown-vehicle", 'model = "paper_attitude"', 'model = "paper_atitude"', "vehicle.model"),
    ("unknown-controller-kind", 'kind = "ppc"', 'kind = "ppcc"', "controller.kind"),
    ("unknown-law", 'law = "projection"', 'law = "projektion"', "controller.ppc.law"),
]


@pytest.mark.parametrize("old, new, dotted", [pytest.param(o, n, d, id=i) for i, o, n, d in BAD])
def test_bad_config_names_file_and_key(tmp_path, old, new, dotted):
    path = write_variant(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    assert names_key(msg, dotted), msg
    assert "\n" not in msg.strip(), msg


def test_names_key_discriminates():
    """The helper above is not vacuous: a message naming another key fails it."""
    msg = "/x/bad.toml: [performance.rho_inf] channel 1 exceeds rho0"
    assert names_key(msg, "performance.rho_inf")
    assert not names_key(msg, "performance.rho0")
    assert not names_key(msg, "controller.ppc.rho_inf")
    assert names_key("/x: [run.duration_s] must be a number", "run.duration_s")
    assert not names_key("/x: [run.duration_s] must be a number", "run.duration")


def test_the_unedited_copy_loads(tmp_path):
    """The edits above are the only reason those variants fail."""
    path = tmp_path / "copy.toml"
    path.write_text(BASE)
    s = load_scenario(path)
    assert s.source == str(path)
    assert s.controller_params.gains[0] == (60.0, 42.5, 64.0)


def test_invalid_toml_syntax(tmp_path):
    path = write_variant(tmp_path, "nu = [1.0, 1.0, 1.0]", "nu = [1.0, 1.0, 1.0")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg and "TOML" in msg and "line" in msg


def test_missing_file(tmp_path):
    path = tmp_path / "does_not_exist.toml"
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)
    assert "no such file" in str(info.value)


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


# ------------------------------------------------------------------------ CLI
def test_cli_run_on_broken_config_exits_2_with_one_line(tmp_path, capsys):
    path = write_variant(tmp_path, "rho0 = [8.0, 8.0, 10.0]", "rho_0 = [8.0, 8.0, 10.0]")
    out = tmp_path / "out"
    code = cli.main(["run", str(path), "--quiet", "--no-figures", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    err = captured.err.strip()
    assert err.count("\n") == 0, captured.err
    assert str(path) in err and "performance.rho_0" in err
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    assert captured.out == ""
    assert not out.exists()  # nothing written for a rejected config


def test_cli_run_range_error_exits_2(tmp_path, capsys):
    path = write_variant(tmp_path, GAINS, "gains = [[60.0, inf, 64.0], [600.0, 595.0, 420.0]]")
    code = cli.main(["run", str(path), "--quiet", "--no-figures", "--out", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert code == 2
    err = captured.err.strip()
    assert err.count("\n") == 0 and str(path) in err and names_key(err, "controller.ppc.gains"), err
    assert "Traceback" not in captured.err


def test_cli_process_exit_code(tmp_path):
    """The real process exit status, not just main()'s return value."""
    path = write_variant(tmp_path, 'disturbance = "paper"', 'disturbance = "papr"')
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ppc_mav.cli",
            "run",
            str(path),
            "--quiet",
            "--no-figures",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert err.count("\n") == 0, proc.stderr
    assert str(path) in err and "plant.disturbance" in err
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "argv, says",
    [
        (["sitl", "--instance", "240", "--count", "20"], "instances 240 to 259 would have system ids 241 to 260"),
        (["sitl", "--count", "300"], "instances 0 to 299 would have system ids 1 to 300"),
        (["sim", "--instance", "250"], "instance 250 would have system id 251"),
        (["autopilot", "--instance", "-1"], "instance -1 would have system id 0"),
        (["autopilot", "--instance", "200", "--count", "64"], "instances 200 to 263"),
    ],
)
def test_instances_past_the_last_system_id_are_one_line(argv, says, capsys):
    """A swarm too large for MAVLink's system ids is said before any process or socket starts."""
    config = str(ROOT / "configs" / "paper_case1_inverse_law.toml")
    with pytest.raises(SystemExit) as exc:
        cli.main([argv[0], config, *argv[1:]])
    text = str(exc.value.code)
    assert says in text and "the instances go from 0 to 249" in text and "\n" not in text


def test_the_bench_refuses_a_swarm_past_the_system_ids_before_measuring(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", "--swarm", "--swarm-max", "400"])
    assert str(exc.value.code) == "ppc-mav bench: --swarm-max must be 1-250 (the vehicles' system ids), got 400"
    assert "machine:" not in capsys.readouterr().out  # nothing measured first


def test_the_free_port_search_stops_at_the_last_system_id():
    from ppc_mav.ports import free_instance, pair_ports

    ap = load_scenario(ROOT / "configs" / "paper_case1_inverse_law.toml").autopilot
    assert free_instance(lambda i: pair_ports(ap.for_instance(i)), 240, count=20) is None
    found = free_instance(lambda i: pair_ports(ap.for_instance(i)), 200, count=4)
    assert found is not None and found + 3 <= ap.last_instance()
