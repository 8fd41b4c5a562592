"""`ppc-mav watch` as a person runs it: in a terminal (tmux), beside a flying pair, read off the screen."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import uuid

from .pair import ROOT, Pair


def test_tmux_is_there():
    """The watch test needs a terminal to read; tmux is it (apt-get install tmux)."""
    assert shutil.which("tmux"), "tmux is not installed: the watch test needs it (apt-get install tmux)"


def _capture(session: str) -> str:
    return subprocess.run(
        ["tmux", "capture-pane", "-p", "-t", session], capture_output=True, text=True, check=False
    ).stdout


def test_watch_shows_the_funnel_of_a_flying_vehicle(tmp_path):
    session = f"ppcwatch-{uuid.uuid4().hex[:8]}"
    err = tmp_path / "watch.err"
    with Pair(autostart="mission") as pair:
        # COLUMNS/LINES from the test's environment would override the pane's real size
        cmd = f"cd {ROOT} && env -u COLUMNS -u LINES {sys.executable} -m ppc_mav.cli watch --instance {pair.instance} --window 5 --seconds 30 --timeout 20 2> {err}"
        subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "110", "-y", "60", cmd], check=True)
        try:
            screen, seen_at = "", None
            deadline = time.monotonic() + 25.0
            while time.monotonic() < deadline:
                time.sleep(0.5)
                screen = _capture(session)
                whole = (
                    "AUTO.MISSION" in screen
                    and all(f"{a}: e (*)" in screen for a in ("roll", "pitch", "yaw"))
                    and screen.count("╰") == 3
                )  # a whole frame, not one caught mid-redraw
                if whole and seen_at is None:
                    seen_at = time.monotonic()
                if whole and time.monotonic() - seen_at > 2.0:  # a couple of seconds of chart scrolled in
                    break
        finally:
            subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True, check=False)
    lines = screen.splitlines()
    assert "mode AUTO.MISSION" in screen and " ARMED" in screen and "status ACTIVE" in screen, (
        screen,
        err.read_text() if err.exists() else "",
    )
    rows = {ln.split()[0]: ln.split() for ln in lines if ln.split()[:1] in (["roll"], ["pitch"], ["yaw"])}
    assert set(rows) == {"roll", "pitch", "yaw"}, screen
    for name, cols in rows.items():
        e, lower, upper, margin = (float(c) for c in cols[1:5])
        assert lower < e < upper and 0.0 < margin <= 1.0, (name, cols)  # the funnel holds in the mission
    assert "min margin" in screen
    chart_lines = [ln for ln in lines if ln.startswith("│")]
    assert sum("*" in ln for ln in chart_lines) >= 3 and sum("-" in ln for ln in chart_lines) >= 6, screen
