"""Wall time of the README's commands, cold (first run) and warm, as a table.

    python scripts/first_run_times.py                 # demo, run, sweep, bench --smoke
    python scripts/first_run_times.py --only demo run_case2
    python scripts/first_run_times.py --tests         # also the README's test command (long)
    python scripts/first_run_times.py --estimates     # and write the first-run notices' estimates

Cold: NUMBA_CACHE_DIR points at a new empty directory, so every numba kernel
compiles in the command's own processes (with NUMBA_CACHE_DIR set numba
neither reads nor writes ``__pycache__``); the script checks the directory
was filled. Warm: the same command again with that directory. Every command
runs from the repository root, output to a temporary folder, on the same
instance number (so run nothing else on that instance meanwhile).

The README's "Times" table is rendered from this script's ``--json`` output,
kept in ``docs/bench.json`` by ``python -m ppc_mav.docs_figures --bench times --write``.
The cold runs' "compiled in N s" lines are read back too: with
``--estimates`` the longest of each kind goes into the file the first-run
notice ("compiling the controller, first run only: about N s") reads
(:data:`ppc_mav.firstrun.ESTIMATES_FILE`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from ppc_mav import firstrun  # noqa: E402  (the checkout's, whichever Python runs this)
from ppc_mav.bench_machine import machine  # noqa: E402

PPC = [sys.executable, "-m", "ppc_mav.cli"]


def commands(out: Path, instance: int) -> dict[str, tuple[str, list[str]]]:
    """name -> (as the README writes it, argv)."""
    return {
        "demo": ("ppc-mav demo", PPC + ["demo", "--out", str(out / "demo"), "--instance", str(instance), "--quiet"]),
        "run_case1": (
            "ppc-mav run configs/paper_case1.toml",
            PPC + ["run", "configs/paper_case1.toml", "--out", str(out / "c1"), "--quiet"],
        ),
        "run_case2": (
            "ppc-mav run configs/paper_case2.toml",
            PPC + ["run", "configs/paper_case2.toml", "--out", str(out / "c2"), "--quiet"],
        ),
        "sweep": (
            "ppc-mav sweep configs/sweep_case1_inertia.toml",
            PPC + ["sweep", "configs/sweep_case1_inertia.toml", "--out", str(out / "sweep"), "--quiet"],
        ),
        "bench_smoke": ("ppc-mav bench --smoke", PPC + ["bench", "--smoke"]),
        "bench": ("ppc-mav bench", PPC + ["bench"]),
        "tests": (
            "python -m pytest -q -n auto --ignore=tests/e2e && python -m pytest -q tests/e2e",
            [
                "sh",
                "-c",
                f"{sys.executable} -m pytest -q -n auto --ignore=tests/e2e -p no:cacheprovider && "
                f"{sys.executable} -m pytest -q tests/e2e -p no:cacheprovider",
            ],
        ),
    }


def cache_files(path: str) -> int:
    return sum(1 for _, _, files in os.walk(path) for f in files if f.endswith((".nbi", ".nbc")))


def timed(argv: list[str], cache: str) -> tuple[float, int, str, dict[str, int]]:
    """Wall seconds, exit code, last line of output, and the compile times it printed."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0 = time.monotonic()
    proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    text = proc.stdout + proc.stderr
    tail = text.strip().splitlines()[-1:] or [""]
    return wall, proc.returncode, tail[0], firstrun.compile_times(text)


def write_estimates(compiled: dict[str, int], path: Path = firstrun.ESTIMATES_FILE) -> None:
    """The first-run notices' estimates: ``compiled``, kind -> seconds, with the machine."""
    report = {
        "command": "python scripts/first_run_times.py --estimates",
        "cpu": machine(measure=False)["cpu"],
        "cores": os.cpu_count(),
        "python": sys.version.split()[0],
        "seconds": dict(sorted(compiled.items())),
    }
    path.write_text(json.dumps(report, indent=1) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="+", help="names: demo run_case1 run_case2 sweep bench_smoke bench tests")
    p.add_argument("--tests", action="store_true", help="also time the test suite (about a quarter of an hour)")
    p.add_argument("--instance", type=int, default=31, help="vehicle instance for the demo (ports)")
    p.add_argument("--json", metavar="FILE", help="also write the rows to FILE (read by ppc_mav.docs_bench)")
    p.add_argument(
        "--estimates",
        action="store_true",
        help=f"write the cold runs' compile times into {firstrun.ESTIMATES_FILE.relative_to(ROOT)} "
        "(the first-run notices' estimates)",
    )
    args = p.parse_args(argv)
    rows = []
    compiled: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        table = commands(tmp / "out", args.instance)
        names = args.only or ["demo", "run_case1", "run_case2", "sweep", "bench_smoke"] + (
            ["tests"] if args.tests else []
        )
        for name in names:
            shown, cmd = table[name]
            cache = tempfile.mkdtemp(dir=tmp, prefix=f"numba-{name}-")
            cold, rc1, tail1, seen = timed(cmd, cache)
            if rc1 == 0:
                for what, seconds in seen.items():
                    compiled[what] = max(compiled.get(what, 0), seconds)
            filled = cache_files(cache)
            # a fresh output folder: a sweep given its old one would resume and fly nothing
            warm, rc2, tail2, _ = timed(commands(tmp / "out-warm", args.instance)[name][1], cache)
            rows.append((shown, cold, warm, filled, rc1, rc2))
            print(
                f"{shown}: cold {cold:.1f} s (exit {rc1}, {filled} cache files written), warm {warm:.1f} s "
                f"(exit {rc2})",
                file=sys.stderr,
                flush=True,
            )
            for rc, tail in ((rc1, tail1), (rc2, tail2)):
                if rc:
                    print(f"  failed: {tail}", file=sys.stderr)
    print(f"{os.cpu_count()} cores, Python {sys.version.split()[0]}")
    print("| command | first run (cold numba cache) | later runs |")
    print("|---|---|---|")
    for shown, cold, warm, _filled, rc1, rc2 in rows:
        bad = "" if rc1 == rc2 == 0 else " (failed)"
        print(f"| `{shown}` | {cold:.0f} s | {warm:.0f} s{bad} |")
    if args.json:
        keys = ("command", "cold_s", "warm_s", "cache_files", "exit_cold", "exit_warm")
        report = {"cores": os.cpu_count(), "python": sys.version.split()[0], "rows": [dict(zip(keys, r)) for r in rows]}
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
    if args.estimates:
        if not compiled:
            print("first_run_times: no cold run printed a compile time; estimates not written", file=sys.stderr)
            return 1
        write_estimates(compiled)
        print(f"compile estimates, s: {compiled} (written to {firstrun.ESTIMATES_FILE.relative_to(ROOT)})")
    return 0 if all(r[4] == r[5] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
