"""The inner ring stays pure (shared/STYLE.md, point 1): the controller math
and the physics import only numpy, scipy, the standard library and each
other -- no sockets, no MAVLink, no threads, no plotting, no clocks."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# sitl/server.py and sitl/swarm.py are the SITL's own thin I/O ring around the physics
OUTER = {ROOT / "sitl" / "server.py", ROOT / "sitl" / "swarm.py"}
INNER = sorted((ROOT / "ppc_mav" / "control").glob("*.py")) + sorted(
    p for p in (ROOT / "sitl").rglob("*.py") if p not in OUTER)
ALLOWED_THIRD_PARTY = {"numpy", "scipy"}
FORBIDDEN_STDLIB = {"socket", "asyncio", "selectors", "threading", "subprocess", "multiprocessing",
                    "time", "random", "logging", "os", "io"}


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
