"""Rules for the vehicle's new modules (docs/vehicle-modules.md): each is
sans-I/O and stands alone, so the facade can wire them on the simulation clock.

* none opens a socket, reads a clock, starts a thread or logs;
* none imports the simulation engine (``ppc_mav.sim``), the controllers'
  math (``ppc_mav.control``: only the attitude-controller module will), the
  MAVLink codec or the vehicle itself;
* the records, the position controller and the land detector know nothing of
  MAVLink at all; the navigator and the mission protocol only take
  pymavlink's enums and message classes.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from test_architecture import FORBIDDEN_STDLIB, ROOT

AUTOPILOT = ROOT / "ppc_mav" / "autopilot"
NO_MAVLINK = ["topics.py", "posctl.py", "land_detector.py", "estimator.py", "battery.py"]
MAY_USE_PYMAVLINK = ["navigator.py", "mission_protocol.py", "position_telemetry.py"]
FORBIDDEN_PROJECT = (
    "ppc_mav.sim",
    "ppc_mav.control",
    "ppc_mav.mavlink",
    "ppc_mav.autopilot.vehicle",
    "ppc_mav.autopilot.process",
    "ppc_mav.gcs",
    "ppc_mav.cli",
)


def full_imports(path: Path):
    """(full dotted module, line) per import; relative imports resolved."""
    package = list(path.relative_to(ROOT).parent.parts)
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                yield ".".join(base + ([node.module] if node.module else [])), node.lineno
            else:
                yield node.module, node.lineno


@pytest.mark.parametrize("name", NO_MAVLINK + MAY_USE_PYMAVLINK)
def test_new_modules_are_sans_io_and_stand_alone(name):
    path = AUTOPILOT / name
    for module, line in full_imports(path):
        where = f"{path.relative_to(ROOT)}:{line} imports {module}"
        top = module.split(".")[0]
        assert top not in FORBIDDEN_STDLIB, where
        assert not any(module == f or module.startswith(f + ".") for f in FORBIDDEN_PROJECT), where
        if name in NO_MAVLINK:
            assert top != "pymavlink", where
        if top == "sitl":
            # math only, never the plant; the battery model runs in the autopilot (PX4's battery_simulator)
            allowed = ("sitl.frames", "sitl.geo") + (("sitl.battery",) if name == "battery.py" else ())
            assert module in allowed, where


def test_the_rule_sees_the_files_and_their_imports():
    for name in NO_MAVLINK + MAY_USE_PYMAVLINK:
        assert (AUTOPILOT / name).is_file(), name
    seen = {m for m, _ in full_imports(AUTOPILOT / "posctl.py")}
    assert {"sitl.frames", "ppc_mav.autopilot.topics", "math"} <= seen
