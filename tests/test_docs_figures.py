"""The measured numbers of README.md and docs/*.md are the code's and the machine's.

Three layers, cheapest first:

* each page's generated blocks are exactly what ``docs/figures.json`` (the
  code's results) and ``docs/bench.json`` (the machine's timings) render
  to (no hand edit, no stale paste); the timings cannot be re-measured on a
  shared machine, so the committed file must say where, when, under what
  load and by which command they were taken;
* the cheap part of ``figures.json`` -- the compiled runs marked cheap and
  the feasibility bound, a few seconds -- is re-measured now and must agree
  within :data:`ppc_mav.docs_figures.TOLERANCE`;
* ``-m bench``: every number re-measured (minutes: numpy-engine runs
  and two sweeps).

A failure means the code's behaviour changed: rerun
``python -m ppc_mav.docs_figures --write`` and read the diff of the page;
for a timing table edited by hand, ``python -m ppc_mav.docs_figures --render``
(or ``--bench --write`` to measure again).
"""

from __future__ import annotations

import json
import math
import re

import pytest

from ppc_mav import docs_figures as df


def stored() -> dict:
    return json.loads(df.STORE.read_text())


@pytest.mark.parametrize("page", df.PAGES, ids=lambda p: p.name)
def test_the_page_holds_what_the_stored_numbers_render_to(page):
    blocks = df.page_blocks(page.read_text())
    rendered = df.render(page)
    assert rendered and set(blocks) == set(rendered), "blocks on the page and blocks the script renders differ"
    for name, text in rendered.items():
        assert blocks[name] == text, f"block {name!r} of {page.name} is not what the script renders"


def test_a_hand_edit_of_a_timing_table_is_caught():
    """The check above is not vacuous for the timings: one digit changed in
    the stored measurement changes what the README must hold."""
    bench = json.loads(df.BENCH_STORE.read_text())
    bench["step_cost"][0]["us_per_step"] *= 1.5
    assert df.render(df.README, bench=bench)["bench"] != df.page_blocks(df.README.read_text())["bench"]


def test_the_stored_timings_say_where_when_and_how():
    from ppc_mav import docs_bench

    bench = json.loads(df.BENCH_STORE.read_text())
    assert bench["command"].startswith(docs_bench.COMMAND)
    m = bench["machine_info"]
    assert m["cpu"] and m["cores"] >= 1
    rendered = {n for page in df.PAGES for n in df.render(page)}
    for part in (p for p in docs_bench.PARTS if p != "times"):  # times: measured on its own, a cold first run
        assert part in bench, part
        when = bench["measured"][part]
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", when["date_utc"]), part
        assert len(when["load_average"]) == 3, part
    assert {"bench", "pair", "parts"} <= rendered
    # what the blocks say about the machine is the file's
    assert m["cpu"] in df.page_blocks(df.README.read_text())["bench"]
    assert m["cpu"] in df.page_blocks(df.SITL_PAGE.read_text())["pair"]


def test_every_figure_the_page_shows_is_one_the_script_writes():
    text = df.PAGE.read_text()
    for name in ("case2_yaw_cap.png", "case2_breaks.png"):
        assert f"figures/{name}" in text
        assert (df.FIGURES / name).stat().st_size > 5000, name


def _projection(key: str) -> bool:
    row = next((r for r in df.ROWS if r.key == key), None)
    if row is None:
        return False
    s = row.scenario()
    return getattr(s.controller_params, "law", None) == "projection"


def _close(path: str, got, want, projection: bool) -> None:
    if isinstance(want, (bool, str)) or want is None:
        assert got == want, path
        return
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for k in want:
            _close(f"{path}.{k}", got[k], want[k], projection)
        return
    if isinstance(want, list):
        assert len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want)):
            _close(f"{path}[{i}]", g, w, projection)
        return
    tol = df.TOLERANCE
    if projection:
        # the rounding-sensitive law: margins to the rounding batch's spread, the rest loosely
        if "margin" in path and "axis" not in path:
            assert abs(got - want) <= tol["projection_abs_margin"], (path, got, want)
        elif not path.endswith("_t_s"):
            assert math.isclose(got, want, rel_tol=tol["projection_rel"], abs_tol=1e-9), (path, got, want)
        return
    assert math.isclose(got, want, rel_tol=tol["exact_rel"], abs_tol=1e-12), (path, got, want)


def _compare(fresh: dict, want: dict) -> None:
    for key, row in fresh["rows"].items():
        got = df._clean(row)
        got.pop("engine")
        ref = dict(want["rows"][key])
        ref.pop("engine")
        _close(f"rows.{key}", got, ref, _projection(key))
    _close("cap", df._clean(fresh["cap"]), want["cap"], False)


def test_the_cheap_numbers_regenerate():
    """A few seconds: the compiled rows marked cheap and the yaw cap."""
    _compare(df.measure(cheap_only=True), stored())


@pytest.mark.bench
def test_every_number_regenerates():
    """Minutes on 2 cores: all rows (numpy ones too), the rounding batch, the sweeps."""
    fresh = df._clean(df.measure())
    want = stored()
    _compare(fresh, want)
    assert fresh["breaks"] == want["breaks"]
    assert fresh["gyro"] == want["gyro"]
    assert fresh["sweep_example"]["funnel_held"] == want["sweep_example"]["funnel_held"]
    assert (
        abs(fresh["sweep_example"]["min_funnel_margin"]["min"] - want["sweep_example"]["min_funnel_margin"]["min"])
        < 1e-6
    )
    for law in ("projection", "inverse"):
        for k in ("min", "median", "max"):
            assert abs(fresh["rounding"][law][k] - want["rounding"][law][k]) <= df.TOLERANCE["projection_abs_margin"]


def test_the_step_parts_measurement_still_reaches_the_vehicle_it_times():
    """``--bench parts`` times the vehicle's pieces through their attributes;
    a refactor that moves one must fail here, not at the next regeneration.
    Only that it runs and gives a time for every piece: not the times."""
    from ppc_mav import docs_bench

    parts = docs_bench.step_parts()
    assert parts["law"].endswith(".step_checked")  # the hot path's call, what the pair runs
    assert set(parts["us"]) >= {"decode_state", "measurement", "mission_reference", "control_law", "sitl_physics"}
    assert all(v > 0 for v in parts["us"].values()), parts["us"]
