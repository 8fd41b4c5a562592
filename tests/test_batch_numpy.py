"""The plain-numpy batch engine reproduces the single-vehicle reference and
the compiled batch kernel, and keeps diverging vehicles to themselves.

How close two correct engines stay depends on how much the closed loop
amplifies rounding. The engines differ only in the order of a few operations
(the disturbance as ``sin(wt + pi/2)`` here and ``cos(wt)`` in the
reference, ``w / b`` against ``b^-1 @ w``, the order of sums), so they start
from differences near 1e-16 relative. What the loop then does with them is
measured, per vehicle, by the spread of one engine under a 1e-13 rad
perturbation of the initial roll:

* Inverse law on a plant equal to the model: the spread stays below 1e-9
  relative over the whole 2 s run.
* The printed projection law (48), a plant whose inertia differs from the
  model's, or saturation: the loop amplifies rounding, and the spread passes
  1e-9 after 44 to 300 control steps depending on the vehicle (paper_case1:
  1e-10 at 0.19 s, 0.1 rad at 0.24 s). Beyond that point a difference
  between engines says nothing about either.

So each vehicle is compared over the stretch where the spread stays below
1e-9 (the whole run, or at least 40 steps), with fixed tolerances there: the
attitude to 1e-9 rad, the loop's signals (y, v, u, z, delta_true) to 1e-8
relative to their scale, the observer's estimate and weight norm to 1e-5.
The observer's looser bound is measured, not assumed: its finite-time term
k0 sig(s)^(9/11) has a slope unbounded at s = 0, and under the same 1e-13
perturbation its outputs spread about a thousand times more than the loop's.
The largest differences measured (batch against the reference, and against
the compiled kernel) are 3e-10 relative for the loop's signals, 5e-11 rad
for the attitude and 7e-7 relative for the observer; ``pytest -s`` prints
them per vehicle.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ppc_mav.config import load_scenario
from ppc_mav.sim import batch_numpy, compiled
from ppc_mav.sim.closed_loop import simulate

CONFIGS = Path(__file__).resolve().parent.parent / "configs"

LONG_S = 2.0  #: horizon of the batch and of the contractive comparisons
AMPLIFYING_S = 0.3  #: horizon of the reference runs for the amplifying vehicles
LOOP_TOL = 1e-8  #: the loop's signals, relative to their scale, over the compared stretch
OBSERVER_TOL = 1e-5  #: the observer's estimate and weight norm, likewise
ATTITUDE_TOL_RAD = 1e-9  #: fixed tolerance on the attitude over the compared stretch
SPREAD_LIMIT = 1e-9  #: compare while the perturbation spread stays below this
MIN_SAMPLES = 40  #: the compared stretch covers at least 40 control steps
SIGNALS = ("y", "v", "u", "z", "delta_hat", "w_norm", "delta_true")
#: The loop's own signals, whose spread says whether rounding has been amplified.
LOOP = ("y", "v", "u", "z", "delta_true")
OBSERVER = ("delta_hat", "w_norm")

pytestmark = pytest.mark.skipif(not compiled.available(), reason="packing needs numba (the `fast` extra)")


def load(name, seconds=LONG_S):
    return shortened(load_scenario(CONFIGS / name), seconds)


def shortened(s, seconds):
    return dataclasses.replace(s, run=dataclasses.replace(s.run, duration_s=seconds, transient_s=seconds / 2))


def with_controller(s, **changes):
    return dataclasses.replace(s, controller_params=dataclasses.replace(s.controller_params, **changes))


def with_sigma(s, lower, upper):
    """Asymmetric funnel: the scenario's and the controller's copy of the spec."""
    perf = dataclasses.replace(s.performance, sigma_lower=lower, sigma_upper=upper)
    return with_controller(dataclasses.replace(s, performance=perf), performance=perf)


def with_x0(s, scale):
    return dataclasses.replace(s, initial_state=tuple(float(v) for v in np.array(s.initial_state) * scale))


def with_inertia(s, scale):
    return dataclasses.replace(s, plant_params=s.nominal_params.scaled(scale))


def with_disturbance(s, amplitude):
    return dataclasses.replace(s, disturbance=dataclasses.replace(s.disturbance, amplitude=amplitude))


def perturbed(s, by=1e-13):
    x0 = list(s.initial_state)
    x0[0] += by
    return dataclasses.replace(s, initial_state=tuple(x0))


def fleet():
    """(scenario, contractive) pairs: vehicles differing in plant inertia,
    initial attitude, gains, disturbance amplitude, funnel shape, law and
    saturation."""
    case1, case2 = load("paper_case1.toml"), load("paper_case2.toml")
    inverse = with_controller(case1, law="inverse")
    k1, k2 = (np.array(g) for g in case1.controller_params.gains)
    gains = (tuple(1.3 * k1), tuple(0.7 * k2))
    return [
        (with_x0(inverse, [0.7, 0.9, 0.6, 1, 1, 1]), True),
        (
            with_sigma(
                with_controller(with_disturbance(inverse, (0.3, -0.2, 0.8)), gains=gains),
                (0.3, 0.3, 0.3),
                (1.0, 1.0, 1.0),
            ),
            True,
        ),
        (with_x0(with_inertia(case1, (1.1, 0.9, 1.05)), [0.7, 0.9, 0.6, 1, 1, 1]), False),
        (with_controller(with_disturbance(case1, (-0.5, 0.3, -1.2)), gains=(tuple(0.8 * k1), tuple(1.2 * k2))), False),
        (with_x0(with_inertia(inverse, (0.85, 1.2, 0.9)), [-0.5, 0.8, 0.9, 1, 1, 1]), False),
        (with_inertia(with_controller(case2, law="inverse"), (1.15, 1.1, 0.8)), False),
        (with_x0(case2, [0.9, 0.6, 0.8, 1, 1, 1]), False),
    ]


def run_batch(scenarios, engine=None, arrays=None):
    r = scenarios[0].run
    arrays = batch_numpy.pack_arrays(scenarios) if arrays is None else arrays
    return (engine or batch_numpy.run)(
        arrays,
        len(scenarios),
        steps=r.steps,
        dt=1.0 / r.control_rate_hz,
        substeps=r.physics_substeps,
        record_every=r.record_every,
    )


def compiled_run(arrays, n, **run):
    return compiled.run(compiled.Packed(arrays=arrays, n_vehicles=n), **run)


def row(out, i, samples=None):
    """Vehicle ``i``'s records (the first ``samples``), in the reference's layout."""
    return {key: out[key][i, :samples] for key in SIGNALS}


def reference_rows(s):
    ts = simulate(s, engine="numpy").timeseries
    return {
        "y": ts.y,
        "v": ts.v,
        "u": ts.u,
        "z": ts.z,
        "delta_hat": ts.delta_hat[:, 1],
        "w_norm": ts.w_norm[:, 1],
        "delta_true": ts.delta_true[:, 1],
    }


def difference(a, b, keys=SIGNALS):
    """Per sample, the largest difference over the signals ``keys``, each
    relative to its own scale over the run (at least 1)."""
    worst = 0.0
    for key in keys:
        assert a[key].shape == b[key].shape, key
        scale = max(1.0, float(np.max(np.abs(a[key]))))
        d = np.abs(a[key] - b[key]).reshape(a[key].shape[0], -1).max(axis=1) / scale
        worst = np.maximum(worst, d)
    return worst


def check_agreement(reference, spread, other, contractive):
    """``other`` agrees with ``reference`` as the module docstring says.

    Returns the largest relative difference of the loop's signals and of the
    observer's, the largest attitude difference in rad, the largest spread
    and the number of samples compared.
    """
    beyond = np.flatnonzero(spread > SPREAD_LIMIT)
    n = int(beyond[0]) if beyond.size else spread.size
    assert n >= MIN_SAMPLES, n
    if contractive:
        assert n == spread.size, n  # the loop really does not amplify over the whole run
    loop = float(difference(reference, other, LOOP)[:n].max())
    obs = float(difference(reference, other, OBSERVER)[:n].max())
    y_rad = float(np.abs(reference["y"][:n] - other["y"][:n]).max())
    assert loop <= LOOP_TOL, loop
    assert obs <= OBSERVER_TOL, obs
    assert y_rad <= ATTITUDE_TOL_RAD, y_rad
    return {"loop": loop, "observer": obs, "y_rad": y_rad, "spread": float(spread[:n].max()), "samples": n}


@pytest.fixture(scope="module")
def flown():
    vehicles = fleet()
    arrays = batch_numpy.pack_arrays([s for s, _ in vehicles])
    return vehicles, arrays, run_batch([s for s, _ in vehicles], arrays=arrays)


def test_batch_reproduces_single_reference_runs(flown):
    vehicles, _, out = flown
    assert np.all(out["recorded"] == out["t"].size)
    seen = []
    for i, (s, contractive) in enumerate(vehicles):
        short = s if contractive else shortened(s, AMPLIFYING_S)
        ref = reference_rows(short)
        n = ref["y"].shape[0]
        assert np.array_equal(out["yd"][i, :n], simulate(short).timeseries.yd)
        spread = difference(ref, reference_rows(perturbed(short)), LOOP)
        seen.append(check_agreement(ref, spread, row(out, i, n), contractive))
    print("\nbatch_numpy vs reference :", seen)
    assert not np.allclose(out["y"][0], out["y"][1])  # the vehicles really differ


def test_batch_reproduces_the_compiled_kernel(flown):
    vehicles, arrays, out = flown
    scenarios = [s for s, _ in vehicles]
    fast = run_batch(scenarios, engine=compiled_run, arrays=arrays)
    shifted = {k: v.copy() for k, v in arrays.items()}
    shifted["x0"][:, 0] += 1e-13
    fast_shifted = run_batch(scenarios, engine=compiled_run, arrays=shifted)
    assert np.array_equal(fast["recorded"], out["recorded"])
    assert np.array_equal(fast["yd"], out["yd"])
    assert np.array_equal(fast["t"], out["t"])
    seen = []
    for i, (_, contractive) in enumerate(vehicles):
        spread = difference(row(fast, i), row(fast_shifted, i), LOOP)
        seen.append(check_agreement(row(fast, i), spread, row(out, i), contractive))
    print("\nbatch_numpy vs compiled :", seen)


def test_diverging_vehicles_leave_the_others_alone():
    inverse = load("paper_case1_inverse_law.toml", seconds=0.1)
    calm = [inverse, with_x0(load("paper_case2.toml", seconds=0.1), [0.5, 0.7, 0.9, 1, 1, 1])]
    wild = [with_controller(inverse, gains=((6e4,) * 3, (6e5,) * 3)), with_disturbance(inverse, (1e8, 1e8, 1e8))]
    alone = run_batch(calm)
    mixed = run_batch([calm[0], wild[0], calm[1], wild[1]])
    nrec = mixed["t"].size
    for key in SIGNALS + ("yd",):
        assert np.array_equal(mixed[key][[0, 2]], alone[key]), key
    assert np.array_equal(mixed["recorded"][[0, 2]], [nrec, nrec])
    stopped = mixed["recorded"][[1, 3]]
    assert np.array_equal(stopped, run_batch(wild, engine=compiled_run)["recorded"])
    assert 0 < stopped[0] < stopped[1] < nrec  # two divergences, at different steps
    for i, j in zip((1, 3), stopped):
        for key in SIGNALS:
            assert np.all(np.isfinite(mixed[key][i, :j])), key
            assert np.all(np.isnan(mixed[key][i, j:])), key


def test_keys_shapes_and_dtypes_match_the_compiled_kernel():
    """The time series, ``recorded`` and ``t``; the compiled kernel also
    returns its metric accumulators (``metrics_*``), which this engine does
    not keep."""
    s = load("paper_case2.toml", seconds=0.01)
    arrays = batch_numpy.pack_arrays([s, s])
    for steps, every in ((10, 3), (0, 1), (9, 3)):
        kw = dict(steps=steps, dt=1e-3, substeps=2, record_every=every)
        a, b = compiled_run(arrays, 2, **kw), batch_numpy.run(arrays, 2, **kw)
        assert set(b) == set(SIGNALS) | {"yd", "recorded", "t"}
        assert all(key.startswith("metrics_") for key in set(a) - set(b)), sorted(a)
        for key in b:
            assert a[key].shape == b[key].shape and a[key].dtype == b[key].dtype, key
        assert np.array_equal(a["t"], b["t"])
        assert np.array_equal(a["recorded"], b["recorded"])


def test_bad_run_arguments_are_errors():
    s = load("paper_case1.toml", seconds=0.01)
    arrays = batch_numpy.pack_arrays([s])
    with pytest.raises(ValueError, match="record_every"):
        batch_numpy.run(arrays, 1, steps=10, dt=1e-3, substeps=1, record_every=0)
    with pytest.raises(ValueError, match="n_vehicles"):
        batch_numpy.run(arrays, 2, steps=10, dt=1e-3, substeps=1, record_every=1)


def test_pack_arrays_says_why_it_cannot(monkeypatch):
    with pytest.raises(compiled.NotCompilable, match="vehicle model 'chain3'"):
        batch_numpy.pack_arrays([load("chain3_mimo.toml", seconds=0.01)])
    monkeypatch.setattr(compiled, "available", lambda: False)
    with pytest.raises(compiled.NotCompilable, match="numba"):
        batch_numpy.pack_arrays([load("paper_case1.toml", seconds=0.01)])
