"""The compiled kernels' disk cache is dropped when a source inlined into them
changed, wherever numba keeps it: numba checks only the file a kernel is
written in, so an edit of the law would otherwise fly the old law."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

numba = pytest.importorskip("numba")

from ppc_mav import kernels  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def test_the_cache_is_looked_for_where_numba_writes_it(tmp_path):
    """A kernel compiled in a process with NUMBA_CACHE_DIR set lands in the
    directory the stale-cache check reads."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    code = (
        "import numpy as np\n"
        "from ppc_mav import kernels\n"
        "from ppc_mav.kernels import probe\n"
        "a = np.zeros(8)\n"
        "probe.fma_chains(a, a.copy(), a.copy(), a.copy(), 1, 0.5, 0.1)\n"
        "print(kernels._cache_dir())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    where = Path(out.stdout.strip().splitlines()[-1])
    assert tmp_path in where.parents
    assert list(where.glob("probe.fma_chains*.nbi")), sorted(p.name for p in tmp_path.rglob("*"))
    assert (where / "kernels-sources.sha256").exists()


def test_a_cache_of_other_sources_is_dropped_and_one_of_these_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    where = kernels._cache_dir()
    assert tmp_path in where.parents
    stale = where / "lanes.fly-1.py311.nbi"
    stale.write_bytes(b"compiled from other sources")
    (where / "kernels-sources.sha256").write_text("the hash of other sources")
    kernels._drop_stale_cache()
    assert not stale.exists()
    fresh = where / "lanes.fly-1.py311.nbi"
    fresh.write_bytes(b"compiled from these sources")
    kernels._drop_stale_cache()
    assert fresh.exists()
