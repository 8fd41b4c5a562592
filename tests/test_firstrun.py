"""The first-run notice: its estimates are measured, and its own lines read back."""

from __future__ import annotations

import io
import json

import pytest

from ppc_mav import firstrun

#: what the processes announce (autopilot, SITL, run and sweep)
KINDS = ("controller", "rig physics", "offline engine")


def test_the_done_line_an_announcer_prints_is_read_back():
    out = io.StringIO()
    a = firstrun.Announcer("ppc-mav run", "offline engine", stream=out).start()
    a._say()  # as its timer would, when the work takes long
    a.done()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("ppc-mav run: compiling the offline engine, first run only: about ")
    assert firstrun.compile_times(out.getvalue()) == {"offline engine": 0}


def test_compile_times_keeps_the_longest_of_each_kind_and_nothing_else():
    text = "\n".join(
        [
            "autopilot: compiling the controller, first run only: about 3 s",
            "autopilot: controller compiled in 3 s (cached for the next runs)",
            "sitl: rig physics compiled in 6 s (cached for the next runs)",
            "autopilot: controller compiled in 11 s (cached for the next runs)",
            "ppc-mav run: offline engine compiled in 19 s (cached for the next runs)",
            "a flight log line that says compiled in 5 s",
        ]
    )
    assert firstrun.compile_times(text) == {"controller": 11, "rig physics": 6, "offline engine": 19}


@pytest.mark.parametrize("what", KINDS)
def test_every_announced_kind_has_a_measured_estimate(what):
    report = json.loads(firstrun.ESTIMATES_FILE.read_text())
    assert report["command"] == "python scripts/first_run_times.py --estimates"
    assert report["cpu"] and report["cores"] >= 1
    assert isinstance(report["seconds"][what], int) and report["seconds"][what] >= 0
    assert firstrun.estimate_s(what) == max(1, report["seconds"][what])


def test_the_notice_says_the_measured_estimate(tmp_path, monkeypatch):
    path = tmp_path / "first_compile.json"
    path.write_text(json.dumps({"seconds": {"controller": 7}}))
    monkeypatch.setattr(firstrun, "ESTIMATES_FILE", path)
    out = io.StringIO()
    a = firstrun.Announcer("autopilot", "controller", stream=out).start()
    a._say()
    a.done()
    assert "autopilot: compiling the controller, first run only: about 7 s" in out.getvalue()
    assert firstrun.estimate_s("rig physics") == firstrun.UNKNOWN_ESTIMATE_S  # a kind never measured


@pytest.mark.parametrize("text", ["", "not json", "[1, 2]", '{"seconds": "many"}', '{"seconds": {"controller": "x"}}'])
def test_a_missing_or_broken_estimates_file_gives_the_fallback_not_a_crash(tmp_path, monkeypatch, text):
    path = tmp_path / "first_compile.json"
    if text:
        path.write_text(text)
    monkeypatch.setattr(firstrun, "ESTIMATES_FILE", path)
    assert firstrun.estimate_s("controller") == firstrun.UNKNOWN_ESTIMATE_S
