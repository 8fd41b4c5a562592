"""docs/extending.md, done as it says: its files written as they stand, its commands run."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from ppc_mav.config import ConfigError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "extending.md"


def blocks():
    """``(marker, body)`` of every fenced block the page marks with ``<!-- file: NAME -->`` or ``<!-- run -->``."""
    text = PAGE.read_text()
    return re.findall(r"<!-- (file: \S+|run) -->\n```\w*\n(.*?)```", text, flags=re.DOTALL)


@pytest.fixture()
def lab(tmp_path):
    """A directory holding the page's files, as a reader would make it."""
    for marker, body in blocks():
        if marker.startswith("file: "):
            path = tmp_path / marker[len("file: ") :]
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(body)
    return tmp_path


def test_the_page_has_what_the_test_runs():
    names = [m for m, _ in blocks()]
    assert names == [
        "file: mylab/chain4.py",
        "file: chain4_ppc.toml",
        "file: mylab/linearising.py",
        "file: chain4_linearising.toml",
        "run",
    ]


def test_the_commands_fly_both_controllers_on_the_fourth_order_plant(lab, monkeypatch):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(lab), str(ROOT)])}
    (run,) = [body for m, body in blocks() if m == "run"]
    ppc_bin = str(Path(sys.executable).with_name("ppc-mav"))
    for line in run.strip().splitlines():
        words = shlex.split(line)
        assert (
            words[0] == "PYTHONPATH=." and words[1] == "ppc-mav"
        )  # the page's form, run with this interpreter's tools
        done = subprocess.run(
            [ppc_bin, *words[2:]], cwd=lab, env=env, capture_output=True, text=True, timeout=600, check=False
        )
        assert done.returncode == 0, done.stderr
    for name in ("chain4_ppc", "chain4_linearising"):
        out = lab / "runs" / name
        metrics = json.loads((out / "metrics.json").read_text())
        assert (out / "timeseries.npz").exists() and metrics["steps"] == 2000, name
    ppc = json.loads((lab / "runs" / "chain4_ppc" / "metrics.json").read_text())
    assert ppc["observed_subsystems"] == [4]  # the paper's law with its observer flew the user's plant
    monkeypatch.syspath_prepend(str(lab))
    s = load_scenario(lab / "chain4_linearising.toml")
    assert type(s.make_controller()).__name__ == "Linearising" and s.make_model().order == 4


def test_a_name_that_does_not_fit_names_the_key(lab, monkeypatch):
    monkeypatch.syspath_prepend(str(lab))
    page = PAGE.read_text()
    expected = re.search(r"```text\n(.*?)\n```", page, flags=re.DOTALL).group(1)
    toml = lab / "chain4_linearising.toml"
    toml.write_text(toml.read_text().replace("mylab.linearising:Linearising", "mylab.linearising:Linearisng"))
    with pytest.raises(ConfigError) as err:
        load_scenario(toml)
    assert str(err.value).endswith(expected.split(": ", 1)[1]) and "[controller.kind]" in str(err.value)


@pytest.mark.parametrize(
    "where, value, message",
    [
        ("kind", "mylab.nowhere:Thing", "cannot import 'mylab.nowhere'"),
        ("kind", "mylab.chain4:Chain4Params", "does not fit the controller protocol: no init, step"),
        ("model", "mylab.linearising:Linearising", "does not fit the airframe protocol: no 'plant' class"),
    ],
)
def test_protocol_misfits_are_one_line_errors(lab, monkeypatch, where, value, message):
    monkeypatch.syspath_prepend(str(lab))
    toml = lab / "chain4_linearising.toml"
    old = "mylab.linearising:Linearising" if where == "kind" else "mylab.chain4:CHAIN4"
    toml.write_text(toml.read_text().replace(f'{where} = "{old}"', f'{where} = "{value}"'))
    with pytest.raises(ConfigError, match=re.escape(message)) as err:
        load_scenario(toml)
    assert f"[{'controller' if where == 'kind' else 'vehicle'}.{where}]" in str(err.value)
