"""The inner ring stays pure (shared/STYLE.md, point 1): the controller math
and the physics import only numpy, scipy, the standard library and each
other -- no sockets, no MAVLink, no threads, no plotting, no clocks."""

from __future__ import annotations

import ast
import re
import sys
import tokenize
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink_common

ROOT = Path(__file__).resolve().parent.parent
# sitl/server.py and sitl/swarm.py are the SITL's own thin I/O ring around the physics
OUTER = {ROOT / "sitl" / "server.py", ROOT / "sitl" / "swarm.py"}
INNER = sorted((ROOT / "ppc_mav" / "control").glob("*.py")) + sorted(
    p for p in (ROOT / "sitl").rglob("*.py") if p not in OUTER
)
ALLOWED_THIRD_PARTY = {"numpy", "scipy"}
FORBIDDEN_STDLIB = {
    "socket",
    "asyncio",
    "selectors",
    "threading",
    "subprocess",
    "multiprocessing",
    "time",
    "random",
    "logging",
    "os",
    "io",
}


def ring_of(path: Path) -> str:
    return "sitl" if path.is_relative_to(ROOT / "sitl") else "ppc_mav.control"


def imported_modules(path: Path):
    """(absolute top module or resolved relative module, line) per import."""
    package = list(path.relative_to(ROOT).parent.parts)
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                yield ".".join(base + ([node.module] if node.module else [])), node.lineno
            else:
                yield node.module.split(".")[0], node.lineno


@pytest.mark.parametrize("path", INNER, ids=lambda p: str(p.relative_to(ROOT)))
def test_inner_ring_imports(path):
    for module, line in imported_modules(path):
        where = f"{path.relative_to(ROOT)}:{line} imports {module}"
        if "." in module or module in ("sitl", "ppc_mav"):  # inside the project: stay in the ring
            assert module == ring_of(path) or module.startswith(ring_of(path) + "."), where
            continue
        if module in ALLOWED_THIRD_PARTY or module == "__future__":
            continue
        if module in sys.stdlib_module_names:
            assert module not in FORBIDDEN_STDLIB, where
            continue
        raise AssertionError(where + " (not numpy, scipy or the standard library)")


def test_the_check_sees_the_files():
    names = {p.name for p in INNER}
    assert {"ppc.py", "observer.py", "integrators.py", "paper_attitude.py"} <= names


# ---------------------------------------------------------------- the outer rings
PROJECT = sorted((ROOT / "ppc_mav").rglob("*.py")) + sorted((ROOT / "sitl").rglob("*.py"))
KERNELS = ROOT / "ppc_mav" / "kernels"
AUTOPILOT = ROOT / "ppc_mav" / "autopilot"
#: the command-line entry points: they wire, nothing imports them
CLI = {"ppc_mav.cli", "ppc_mav.gcs.cli"}


def full_imports(path: Path):
    """Every imported module of ``path`` as a dotted name, relative imports resolved."""
    package = list(path.relative_to(ROOT).parent.parts)
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - (node.level - 1)] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            yield module, node.lineno
            for alias in node.names:  # `from . import compiled` imports a module too
                yield f"{module}.{alias.name}", node.lineno


def where(path, line, module):
    return f"{path.relative_to(ROOT)}:{line} imports {module}"


@pytest.mark.parametrize("path", PROJECT, ids=lambda p: str(p.relative_to(ROOT)))
def test_numba_is_imported_by_the_kernels_only(path):
    if path.is_relative_to(KERNELS):
        return
    for module, line in full_imports(path):
        assert module.split(".")[0] != "numba", where(path, line, module)


@pytest.mark.parametrize("path", sorted(AUTOPILOT.glob("*.py")), ids=lambda p: p.name)
def test_the_autopilot_does_not_import_the_offline_simulator(path):
    for module, line in full_imports(path):
        assert not (module == "ppc_mav.sim" or module.startswith("ppc_mav.sim.")), where(path, line, module)


@pytest.mark.parametrize("path", PROJECT, ids=lambda p: str(p.relative_to(ROOT)))
def test_nothing_imports_the_command_line(path):
    dotted = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    if dotted in CLI:
        return
    for module, line in full_imports(path):
        assert module not in CLI, where(path, line, module)


def test_the_rules_see_what_they_forbid():
    """The import walker finds the imports the rules are about, so a rule cannot pass by seeing nothing."""
    attitude = dict(full_imports(AUTOPILOT / "attitude.py"))
    assert "ppc_mav.kernels.controller" in attitude and "ppc_mav.control.baseline" in attitude
    vehicle = dict(full_imports(AUTOPILOT / "vehicle.py"))
    assert "ppc_mav.autopilot.handlers" in vehicle and "ppc_mav.autopilot.commander" in vehicle
    lanes = {m for m, _ in full_imports(KERNELS / "lanemath.py")}
    assert "numba" in lanes
    cli = {m for m, _ in full_imports(ROOT / "ppc_mav" / "cli.py")}
    assert "ppc_mav.gcs.cli" in cli or "ppc_mav.gcs.cli.add_parser" in cli


# ---------------------------------------------------------------- one written form
def top_level_functions(path: Path) -> dict[str, ast.FunctionDef]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}


#: the inner-ring modules whose functions the kernels compile (ppc_mav/kernels/law.py)
COMPILED_FROM = [
    ROOT / "ppc_mav" / "control" / "attitude_law.py",
    ROOT / "sitl" / "dynamics" / "paper_attitude.py",
    ROOT / "sitl" / "integrators.py",
    ROOT / "ppc_mav" / "trajectories.py",
    ROOT / "ppc_mav" / "analysis" / "metrics.py",
]
#: the files that evaluate the attitude law (the reference, the kernels, the numpy batch);
#: lanemath clamps exp's argument, which is not the law's clip
LAW_EVALUATORS = (
    sorted(p for p in KERNELS.glob("*.py") if p.name != "lanemath.py")
    + [ROOT / "ppc_mav" / "control" / n for n in ("ppc.py", "saturation.py", "backstepping.py", "observer.py")]
    + [ROOT / "ppc_mav" / "sim" / n for n in ("batch_numpy.py", "compiled.py")]
)


def code_only(path: Path) -> str:
    """The file's text with its strings and comments blanked (lines kept), so
    that a rule on code is not tripped by a docstring quoting the formula."""
    lines = path.read_text().splitlines(keepends=True)
    with path.open("rb") as f:
        for tok in tokenize.tokenize(f.readline):
            if tok.type in (tokenize.STRING, tokenize.COMMENT):
                (r0, c0), (r1, c1) = tok.start, tok.end
                for r in range(r0, r1 + 1):
                    line = lines[r - 1]
                    a, b = (c0 if r == r0 else 0), (c1 if r == r1 else len(line.rstrip("\n")))
                    lines[r - 1] = line[:a] + " " * (b - a) + line[b:]
    return "".join(lines)


def occurrences(path: Path, pattern: str):
    text = code_only(path)
    for m in re.finditer(pattern, text):
        yield f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)!r}"


@pytest.mark.parametrize("path", sorted(KERNELS.glob("*.py")), ids=lambda p: p.name)
def test_the_kernels_define_none_of_the_inner_rings_functions(path):
    """The kernels compile the inner ring's functions (ppc_mav/kernels/law.py);
    a kernel module defining one of their names again is a second copy."""
    theirs = {name: src for src in COMPILED_FROM for name in top_level_functions(src)}
    for name, node in top_level_functions(path).items():
        assert name not in theirs, f"{path.relative_to(ROOT)}:{node.lineno} defines {name} again ({theirs.get(name)})"


@pytest.mark.parametrize("path", LAW_EVALUATORS, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_clips_of_the_law_are_written_once(path):
    """sat(v) (56), h(v) (57) and the clamped step are attitude_law.clip,
    .smooth and .elapsed: an evaluator passes them its min and max (or tanh),
    it does not clip, squash or clamp by itself."""
    patterns = [
        r"np\.clip\(",
        r"min\(\s*max\(\s*\w+,\s*-",
        r"np\.minimum\(",
        r"tanh\(\s*\w+\s*/\s*(bound|ub|u_b)\b",
        r"min\(\s*max\(\s*t\s*-",
    ]
    found = [hit for pattern in patterns for hit in occurrences(path, pattern)]
    assert not found, f"{found} (call attitude_law's)"


def test_the_one_clip_is_where_the_rule_looks():
    law = top_level_functions(ROOT / "ppc_mav" / "control" / "attitude_law.py")
    assert {"clip", "smooth", "elapsed", "compensator_rate"} <= set(law)
    assert "clip" not in top_level_functions(ROOT / "ppc_mav" / "control" / "saturation.py")


def test_the_rig_kernel_is_the_integrators_loop():
    """The rig's compiled RK4 calls sitl.integrators.rk4_substeps (the loop of
    zoh_step) rather than writing the stages out again: no loop of its own,
    and no other module of the plant or the SITL sums the RK4 slopes."""
    kernel = top_level_functions(ROOT / "sitl" / "dynamics" / "paper_attitude.py")["rk4_zoh_kernel"]
    assert not [n for n in ast.walk(kernel) if isinstance(n, (ast.For, ast.While))]
    calls = {n.func.id for n in ast.walk(kernel) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert "rk4_substeps" in calls
    for path in sorted((ROOT / "sitl").rglob("*.py")) + sorted((ROOT / "ppc_mav").rglob("*.py")):
        if path == ROOT / "sitl" / "integrators.py":
            continue
        text = path.read_text()
        assert not re.search(r"/ ?6\.0\)\s*\+", text), f"{path.relative_to(ROOT)} sums RK4 slopes itself"
        stage = re.search(r"\+\s*(0\.5\s*\*\s*)?\w+\s*\*\s*k[1-4]\b", text)  # x + h/2 k1 (integrators.rk4_stage)
        assert not stage, f"{path.relative_to(ROOT)} writes an RK4 stage itself: {stage.group(0)!r}"


def test_the_rig_kernels_disturbance_is_the_disturbance_classes_functions():
    """The rig kernel's disturbance (paper_attitude.kernel_disturbance) calls
    the per-axis functions of sitl.disturbances that the classes call, so its
    numbers equal theirs by construction: it evaluates no sine itself."""
    kernel = top_level_functions(ROOT / "sitl" / "dynamics" / "paper_attitude.py")["kernel_disturbance"]
    calls = {n.func.id for n in ast.walk(kernel) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    methods = [
        ast.unparse(n.func) for n in ast.walk(kernel) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
    ]
    assert {"cosine", "sine", "phased_sine"} <= calls and not methods, (calls, methods)
    classes = ast.parse((ROOT / "sitl" / "disturbances.py").read_text())
    used = {n.func.id for n in ast.walk(classes) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert {"cosine", "sine", "phased_sine"} <= used
    assert not re.search(r"np\.(sin|cos)\(", code_only(ROOT / "sitl" / "disturbances.py"))


#: the MAVLink messages' names: a builder of one may carry a rotation word in its name
MAVLINK_MESSAGES = {cls.msgname for cls in mavlink_common.mavlink_map.values()}
#: names that only a rotation-conversion function has
ROTATION_NAMES = re.compile(r"quat|dcm|euler_to|to_euler|wrap_pi|unwrap")


@pytest.mark.parametrize("path", PROJECT, ids=lambda p: str(p.relative_to(ROOT)))
def test_frame_conversions_live_in_sitl_frames(path):
    """Quaternions, DCMs and Euler angles are converted in sitl/frames.py only
    (the physics, the autopilot and the ground tools import it)."""
    if path == ROOT / "sitl" / "frames.py":
        return
    for name, node in top_level_functions(path).items():
        if name.upper() in MAVLINK_MESSAGES:  # a telemetry builder named after its message (ATTITUDE_QUATERNION)
            continue
        assert not ROTATION_NAMES.search(name), f"{path.relative_to(ROOT)}:{node.lineno} defines {name}"
    for module, line in full_imports(path):
        assert module != "sitl.dynamics" + ".frames", where(path, line, module)  # the old home


def test_the_frame_rule_sees_the_conversions():
    names = set(top_level_functions(ROOT / "sitl" / "frames.py"))
    assert {"quat_to_euler", "euler_to_quat", "quat_to_dcm", "dcm_to_quat", "wrap_pi", "unwrap_angle"} <= names
    assert all(ROTATION_NAMES.search(n) for n in ("quat_to_euler", "dcm_to_quat", "wrap_pi", "unwrap_angle"))


# ---------------------------------------------------------------- the vehicle's modules
#: the modules the facade (vehicle.py) wires; each stands alone (docs/vehicle-modules.md)
VEHICLE_MODULES = [
    "attitude.py",
    "commander.py",
    "handlers.py",
    "position_loop.py",
    "reference.py",
    "telemetry.py",
    "topics.py",
]
#: the vehicle's own I/O ring and the processes: no module imports them
ABOVE_THE_MODULES = ("ppc_mav.autopilot.vehicle", "ppc_mav.autopilot.process", "ppc_mav.autopilot.swarm")
CONTROLLERS = ("ppc_mav.control", "ppc_mav.kernels", "ppc_mav.autopilot.attitude")


def _is(module: str, prefixes) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


@pytest.mark.parametrize("name", VEHICLE_MODULES)
def test_the_vehicle_modules_do_not_import_the_facade(name):
    path = AUTOPILOT / name
    for module, line in full_imports(path):
        assert not _is(module, ABOVE_THE_MODULES), where(path, line, module)


@pytest.mark.parametrize("name", ["commander.py", "handlers.py", "position_loop.py", "telemetry.py", "reference.py"])
def test_only_the_attitude_controller_imports_the_controllers(name):
    """The commander decides (arm, modes, failsafes) on records; a mode change
    comes back as a record and the facade restarts the funnel: no module but
    attitude.py reaches the laws."""
    path = AUTOPILOT / name
    for module, line in full_imports(path):
        assert not _is(module, CONTROLLERS), where(path, line, module)


@pytest.mark.parametrize("name", VEHICLE_MODULES)
def test_the_vehicle_modules_are_sans_io(name):
    path = AUTOPILOT / name
    for module, line in full_imports(path):
        assert module.split(".")[0] not in FORBIDDEN_STDLIB, where(path, line, module)
        assert not _is(module, ("ppc_mav.mavlink.codec", "ppc_mav.mavlink.fastcodec", "ppc_mav.mavlink.signing")), (
            where(path, line, module) + " (only the facade encodes and decodes)"
        )


def test_the_module_rules_see_what_they_forbid():
    for name in VEHICLE_MODULES:
        assert (AUTOPILOT / name).is_file(), name
    assert _is("ppc_mav.autopilot.attitude", CONTROLLERS) and _is("ppc_mav.control.ppc", CONTROLLERS)
    handlers = {m for m, _ in full_imports(AUTOPILOT / "handlers.py")}
    assert "ppc_mav.autopilot.commander" in handlers  # the walker sees the modules' imports
    facade = {m for m, _ in full_imports(AUTOPILOT / "vehicle.py")}
    assert any(_is(m, ("ppc_mav.mavlink.codec",)) for m in facade)


@pytest.mark.parametrize("path", PROJECT, ids=lambda p: str(p.relative_to(ROOT)))
def test_course_over_ground_is_computed_in_sitl_frames(path):
    """The direction of horizontal motion, atan2(v_E, v_N), is sitl.frames.course_over_ground:
    the SITL's HIL_GPS, its GNSS fix and the autopilot's GPS_RAW_INT call it."""
    if path == ROOT / "sitl" / "frames.py":
        return
    pattern = r"atan2\(\s*(ve|v_e|v_east)\b|atan2\(\s*self\.velocity_ned_m_s\[1\]"
    found = list(occurrences(path, pattern))
    assert not found, f"{found} (call sitl.frames.course_over_ground)"
