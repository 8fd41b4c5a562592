"""The lockstep hot path's shortcuts give the numbers of the code they stand
in for: the in-place compiled step, the plain-float mission reference, the
telemetry schedule's early exit, the compiled rig and the vehicle's fast
state handling, each against its reference, bit for bit where it says so."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ppc_mav import kernels
from ppc_mav.autopilot.setpoint import MissionReference, ReferenceFilter
from ppc_mav.autopilot.telemetry import Schedule
from ppc_mav.autopilot.vehicle import Vehicle
from ppc_mav.config import load_scenario
from ppc_mav.kernels.controller import CompiledPPC
from ppc_mav.sim import compiled
from ppc_mav.trajectories import Hold, SumOfSines
from sitl import disturbances as dist
from sitl.airframes import Rig
from sitl.dynamics import paper_attitude as pa
from sitl.server import Sitl, compiled_rig_kernel

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
needs_numba = pytest.mark.skipif(not compiled.available(), reason="numba (the 'fast' extra) is not installed")


def scenario(name="paper_case1_inverse_law.toml", **autopilot):
    s = load_scenario(CONFIGS / name)
    return dataclasses.replace(s, autopilot=dataclasses.replace(s.autopilot, autostart="mission", **autopilot))


# ---------------------------------------------------------------- CompiledPPC.step_into
@needs_numba
@pytest.mark.parametrize("name", ["paper_case1.toml", "paper_case2.toml", "paper_case1_inverse_law.toml"])
def test_step_into_is_step_bit_for_bit(name):
    s = load_scenario(CONFIGS / name)
    ctrl = CompiledPPC(s.controller_params, s.make_model())
    x = np.array(s.initial_state).reshape(2, 3)
    r0 = s.reference.derivatives(0.0, 2)
    functional, in_place = ctrl.init(0.0, x, r0), ctrl.init(0.0, x, r0)
    rng = np.random.default_rng(1)
    for k in range(400):
        t = k * 1e-3
        xx = x + rng.normal(0.0, 0.01, size=(2, 3))
        r = s.reference.derivatives(t, 2)
        u, functional, diag = ctrl.step(functional, t, xx, r)
        x6 = np.ascontiguousarray(xx.reshape(6))
        assert ctrl.step_into(in_place, t, x6, r)
        snap = ctrl.snapshot(in_place, x6, r)
        assert np.array_equal(u, snap.u)
        for field in diag._fields:
            assert np.array_equal(getattr(diag, field), getattr(snap, field), equal_nan=True), (field, k)
        for field in ("xhat", "xhat_rate", "W", "W_rate", "gam", "gam_rate", "t_prev"):
            assert np.array_equal(getattr(functional, field), getattr(in_place, field)), (field, k)


@needs_numba
def test_a_non_finite_step_into_changes_no_state():
    s = load_scenario(CONFIGS / "paper_case2.toml")  # saturated: the compensator gamma moves too
    ctrl = CompiledPPC(s.controller_params, s.make_model())
    x = np.array(s.initial_state)
    r = s.reference.derivatives(0.0, 2)
    st = ctrl.init(0.0, x.reshape(2, 3), r)
    for k in range(50):  # non-zero rates, so the next propagation would move the state
        assert ctrl.step_into(st, k * 1e-3, x, r)
    before = st.copy()
    bad = x.copy()
    bad[4] = math.nan
    assert not ctrl.step_into(st, 0.06, bad, r)
    for field in CompiledPPCStateFields:
        assert np.array_equal(getattr(st, field), getattr(before, field)), field
    assert np.any(before.W_rate != 0.0) and np.any(before.gam_rate != 0.0)
    # and the state still works: the next good step is the one the untouched copy gives
    assert ctrl.step_into(st, 0.06, x, r) and ctrl.step_into(before, 0.06, x, r)
    assert np.array_equal(st.propagated, before.propagated)


def _attitude_pair(name):
    from ppc_mav.autopilot.attitude import FALLBACK_BASELINE, AttitudeControl

    s = load_scenario(CONFIGS / name)
    r0 = s.reference.derivatives(0.0, 2)
    x = r0[:2].copy()  # on the reference: the law stays engaged while the tests move about it
    pair = [AttitudeControl("ppc", s.controller_params, FALLBACK_BASELINE, s.make_model()) for _ in range(2)]
    for att in pair:
        att.engage("ppc", 0.0, x, r0)
    return s, x, pair


def _same_attitude(a, b, k):
    assert a.active == b.active and a.next_control_t == b.next_control_t, k
    assert a.u.tobytes() == b.u.tobytes(), k
    for field in a.diag._fields:
        assert np.asarray(getattr(a.diag, field)).tobytes() == np.asarray(getattr(b.diag, field)).tobytes(), (field, k)
    assert a.ctrl_state.buf.tobytes() == b.ctrl_state.buf.tobytes(), k


@needs_numba
@pytest.mark.parametrize("name", ["paper_case1.toml", "paper_case2.toml", "paper_case1_inverse_law.toml"])
def test_the_hot_step_is_step_bit_for_bit(name):
    s, _, (hot, plain) = _attitude_pair(name)
    assert hot._checked is not None  # the compiled step-and-check is what is tried
    rng = np.random.default_rng(3)
    for k in range(300):
        t = k * 1e-3
        r = s.reference.derivatives(t, 2)
        x6 = np.ascontiguousarray((r[:2] + rng.normal(0.0, 0.01, size=(2, 3))).reshape(6))
        assert hot.step_hot(t, x6, r, 1000.0) is None
        assert plain.step(t, x6.reshape(2, 3).copy(), r, 1000.0) is None
        _same_attitude(hot, plain, k)


@needs_numba
@pytest.mark.parametrize("fault", ["left the bounds", "not finite"])
def test_a_hot_step_that_faults_is_steps_fault(fault):
    s, x, (hot, plain) = _attitude_pair("paper_case1_inverse_law.toml")
    for k in range(20):
        t = k * 1e-3
        r = s.reference.derivatives(t, 2)
        hot.step_hot(t, np.ascontiguousarray(x.reshape(6)), r, 1000.0)
        plain.step(t, x.copy(), r, 1000.0)
    bad = x.copy()
    if fault == "not finite":
        bad[1, 0] = math.nan
    else:
        bad[0, 2] += 100.0  # far outside the yaw funnel
    r = s.reference.derivatives(0.02, 2)
    log_hot = hot.step_hot(0.02, np.ascontiguousarray(bad.reshape(6)), r, 1000.0)
    log_plain = plain.step(0.02, bad.copy(), r, 1000.0)
    assert log_hot is not None and log_hot == log_plain and hot.active == "baseline" == plain.active
    assert hot.u.tobytes() == plain.u.tobytes() and hot.next_control_t == plain.next_control_t
    assert hot._checked is None  # the baseline has no compiled step-and-check


CompiledPPCStateFields = ("t0", "c_lower", "c_upper", "xhat", "xhat_rate", "W", "W_rate", "gam", "gam_rate", "t_prev")


@needs_numba
def test_step_into_names_a_wrong_shape():
    s = load_scenario(CONFIGS / "paper_case1.toml")
    ctrl = CompiledPPC(s.controller_params, s.make_model())
    x = np.zeros((2, 3))
    st = ctrl.init(0.0, x, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"x of shape \(6,\).*got \(2, 3\)"):
        ctrl.step_into(st, 0.001, x, np.zeros((3, 3)))


# ---------------------------------------------------------------- the measurement of an ATTITUDE
@needs_numba
def test_the_compiled_measurement_is_the_plain_one_bit_for_bit():
    from ppc_mav.kernels.controller import measured_state
    from sitl.frames import body_rates_to_euler_rates, unwrap_angle, wrap_pi

    rng = np.random.default_rng(4)
    prev = np.array([0.3, -0.2, 3.0])
    out = np.empty(9)
    crossed = 0
    for k in range(3000):
        # wrapped angles as ATTITUDE carries them, the yaw turning fast enough to cross +-pi often
        true = prev + rng.normal(0.0, 0.4, 3) + np.array([0.0, 0.0, 0.9])
        wrapped = tuple(wrap_pi(float(a)) for a in true)
        rates = tuple(rng.normal(0.0, 2.0, 3).tolist())
        first = k % 500 == 0
        assert measured_state(prev, first, *wrapped, *rates, out) == 0
        angles = wrapped if first else tuple(unwrap_angle(p, a) for p, a in zip(prev.tolist(), wrapped))
        want = angles + body_rates_to_euler_rates(angles, rates) + rates
        assert out.tobytes() == np.array(want).tobytes(), k
        crossed += abs(wrapped[2] - wrap_pi(float(prev[2]))) > math.pi
        prev = out[:3].copy()
    assert crossed > 100
    # what it leaves to the plain path, writing nothing
    for bad in ((0.0, math.pi / 2, 0.0, 0.1, 0.2, 0.3), (0.0, math.nan, 0.0, 0.0, 0.0, 0.0), (0.0,) * 5 + (math.inf,)):
        out[:] = 7.0
        assert measured_state(prev, False, *bad, out) == 1 and np.all(out == 7.0), bad
    assert measured_state(np.array([math.nan, 0.0, 0.0]), False, *(0.0,) * 6, out) == 1


# ---------------------------------------------------------------- the mission reference
def test_mission_reference_is_sum_of_sines_bit_for_bit():
    rng = np.random.default_rng(2)
    refs = [load_scenario(CONFIGS / "paper_case1.toml").reference]
    for k in range(60):
        h = int(rng.integers(1, MissionReference.MAX_HARMONICS + 1))
        amp = tuple(tuple(rng.normal(size=int(rng.integers(1, h + 1))).tolist()) for _ in range(3))
        freq = tuple(tuple(rng.uniform(0.0, 20.0, size=len(a)).tolist()) for a in amp)
        phase = tuple(tuple(rng.uniform(-3.0, 3.0, size=len(a)).tolist()) for a in amp) if k % 2 else ()
        offset = tuple(rng.normal(size=3).tolist()) if k % 3 else ()
        refs.append(SumOfSines(amp, freq, phase, offset))
    refs.append(SumOfSines(((0.0,), (0.0, 0.0), (-0.0,)), ((0.0,), (1.0, 2.0), (3.0,))))  # signed zeros
    for ref in refs:
        # compiled (harmonic_sums in numba) and plain Python over lists: both numpy's bits
        pair = (MissionReference(ref), MissionReference(ref, compiled=False))
        assert (pair[0]._kernel is not None) == kernels.available() and pair[1]._kernel is None
        for fast in pair:
            for t in [0.0, 1e-9, 0.001, 1.234, 500.5, *rng.uniform(0.0, 1000.0, 30)]:
                want, got = ref.derivatives(float(t), 2), fast.derivatives2(float(t))
                assert got.shape == want.shape and got.tobytes() == want.tobytes(), (ref, t, fast._kernel)


def test_mission_reference_asks_other_references_directly():
    hold = Hold((0.1, 0.2, 0.3))
    many = SumOfSines(((0.1,) * 8,) * 3, ((1.0,) * 8,) * 3)  # 8 harmonics: numpy sums pairwise
    for ref in (hold, many):
        got = MissionReference(ref).derivatives2(0.7)
        assert got.tobytes() == ref.derivatives(0.7, 2).tobytes()


class NumpyFilter(ReferenceFilter):
    """The setpoint filter's step in its numpy form."""

    def advance(self, dt):
        w = self.bandwidth
        r, rd, rdd = self.state
        rddd = w**3 * (self.command - r) - 3 * w * w * rd - 3 * w * rdd
        self.state = self.state + dt * np.vstack([rd, rdd, rddd])


def test_reference_filter_steps_as_its_numpy_form_bit_for_bit():
    rng = np.random.default_rng(6)
    for _ in range(20):
        w = float(rng.uniform(0.1, 500.0))
        fast, slow = ReferenceFilter(3, w), NumpyFilter(3, w)
        start = rng.normal(size=3)
        fast.reset(start)
        slow.reset(start)
        for k in range(400):
            if k % 40 == 0:
                cmd = 3.0 * rng.normal(size=3)
                fast.set_command(cmd)
                slow.set_command(cmd)
            dt = float(rng.choice([0.001, 0.0005, 0.0]))
            fast.advance(dt)
            slow.advance(dt)
            assert fast.state.tobytes() == slow.state.tobytes()


# ---------------------------------------------------------------- the telemetry schedule
class LinearSchedule(Schedule):
    """The schedule without its early exit: every stream looked at every time."""

    def take_due(self, t):
        out = []
        for k, interval in self.interval.items():
            if interval != math.inf and t + 1e-9 >= self.due[k]:
                out.append(k)
                nxt = self.due[k] + interval
                self.due[k] = nxt if nxt > t else t + interval
        return out


def test_schedule_early_exit_changes_nothing():
    rng = np.random.default_rng(3)
    defaults = {0: 1.0, 1: 0.02, 30: 0.1, 33: math.inf, 350: 0.5}
    fast, slow = Schedule(defaults), LinearSchedule(defaults)
    t = 0.0
    for k in range(20000):
        if k % 997 == 0:
            mid = int(rng.choice([0, 1, 30, 33, 350, 99]))
            interval = float(rng.choice([-1.0, 0.0, 1000.0, 250000.0, -5.0]))
            assert fast.set_interval(mid, interval) == slow.set_interval(mid, interval)
        t += float(rng.choice([0.001, 0.001, 0.0005, 0.3]))  # now and then a gap
        assert fast.take_due(t) == slow.take_due(t), k
    assert fast.due == slow.due


# ---------------------------------------------------------------- the compiled rig
DISTURBANCES = [
    dist.NoDisturbance(3),
    dist.PaperDisturbance(),
    dist.ConstantDisturbance((0.1, -0.2, 0.3)),
    dist.SinusoidDisturbance((0.1, 0.2, -0.3), (1.0, 2.5, 0.3), (0.0, 1.0, -2.0)),
]


def rig_trajectories(kernel, disturbance, steps=1500):
    p = pa.AttitudeParams(rotor_speed_sum_rad_s=1.0)
    plant = pa.PaperAttitudePlant(p, disturbance)
    x0 = [4.5, 4.5, 9.0, 0.1, -0.2, 0.3]
    reference, other = Rig(plant, None, x0), Rig(plant, None, x0, step_kernel=kernel)
    assert other.step_kernel is kernel
    rng = np.random.default_rng(4)
    for k in range(steps):
        u = rng.normal(0.0, 0.05, 3)
        substeps = 1 + k % 3
        for r in (reference, other):
            r.advance(k * 1e-3, u, 1e-3, substeps, armed=k % 50 != 0)
        yield reference.x, other.x


@pytest.mark.parametrize("disturbance", DISTURBANCES, ids=lambda d: type(d).__name__)
def test_rig_kernel_in_plain_python_is_the_numpy_path_bit_for_bit(disturbance):
    for a, b in rig_trajectories(pa.rk4_zoh_kernel, disturbance, steps=150):
        assert np.array_equal(a, b)


@needs_numba
@pytest.mark.parametrize("disturbance", DISTURBANCES, ids=lambda d: type(d).__name__)
def test_compiled_rig_gives_the_numpy_trajectory(disturbance):
    worst = 0.0
    for a, b in rig_trajectories(compiled_rig_kernel(), disturbance):
        worst = max(worst, float(np.abs(a - b).max()))
    assert worst <= 1e-12
    assert worst == 0.0  # in fact the same operations in the same order: identical


@needs_numba
@pytest.mark.parametrize("disturbance", DISTURBANCES, ids=lambda d: type(d).__name__)
def test_the_rig_step_with_its_divergence_test_is_the_plain_step_bit_for_bit(disturbance):
    from ppc_mav.kernels import rig_step_within
    from sitl.server import DIVERGED

    plant = pa.PaperAttitudePlant(pa.AttitudeParams(rotor_speed_sum_rad_s=1.0), disturbance)
    x0 = [4.5, 4.5, 9.0, 0.1, -0.2, 0.3]
    plain = Rig(plant, None, x0, step_kernel=compiled_rig_kernel())
    fused = Rig(plant, None, x0, step_kernel=compiled_rig_kernel(), within_kernel=rig_step_within())
    rng = np.random.default_rng(5)
    for k in range(600):
        u, substeps, armed = rng.normal(0.0, 0.05, 3), 1 + k % 3, k % 50 != 0
        plain.advance(k * 1e-3, u, 1e-3, substeps, armed)
        assert fused.advance_within(k * 1e-3, u, 1e-3, substeps, armed, DIVERGED) is True
        assert fused.x.tobytes() == plain.x.tobytes(), k
        assert fused.attitude_values() == plain.attitude_values(), k
    # a step past the limit is not taken: the state stays, and says so
    before = fused.x.copy()
    assert fused.advance_within(0.6, np.full(3, 1e12), 1e-3, 1, True, DIVERGED) is False
    assert fused.x.tobytes() == before.tobytes() and fused.attitude_values() == plain.attitude_values()
    # without the fused kernel the same contract holds, by stepping and then testing
    alone = Rig(plant, None, x0, step_kernel=compiled_rig_kernel())
    assert alone.within_kernel is None
    assert alone.advance_within(0.0, u, 1e-3, 1, True, 1.0) is False and alone.x.tolist() == x0
    assert alone.advance_within(0.0, u, 1e-3, 1, True, DIVERGED) is True and alone.x.tolist() != x0


def test_rig_without_a_kernel_form_uses_numpy():
    plant = pa.PaperAttitudePlant(pa.AttitudeParams(), lambda t, x: np.array([0.1 * t, 0.0, 0.0]))
    assert pa.kernel_coefficients(plant) is None
    rig = Rig(plant, None, np.zeros(6), step_kernel=pa.rk4_zoh_kernel)
    assert rig.step_kernel is None
    rig.advance(0.0, np.ones(3), 1e-3, 1, True)
    assert rig.x[3] > 0.0


def test_rig_kernel_checks_dt_and_substeps_as_numpy_does():
    rig = Rig(pa.PaperAttitudePlant(), None, np.zeros(6), step_kernel=pa.rk4_zoh_kernel)
    with pytest.raises(ValueError, match="dt must be finite and > 0"):
        rig.advance(0.0, np.zeros(3), 0.0, 1, True)
    with pytest.raises(ValueError, match="substeps"):
        rig.advance(0.0, np.zeros(3), 1e-3, 0, True)


# ---------------------------------------------------------------- the vehicle in lockstep, in memory
class Functional:
    """The compiled law behind its functional interface only: the vehicle's general path."""

    def __init__(self, ctrl):
        self.ctrl = ctrl

    def init(self, *a):
        return self.ctrl.init(*a)

    def restart_funnel(self, *a):
        return self.ctrl.restart_funnel(*a)

    def step(self, *a):
        return self.ctrl.step(*a)


def fly(s, steps, functional=False, kick_at=None):
    """Every datagram the vehicle sends, step by step, flying the SITL in memory."""
    v = Vehicle(s, s.autopilot)
    if functional:
        v.controllers["ppc"] = Functional(v.controllers["ppc"])
    sim = Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)
    sent = []
    try:
        for k in range(steps):
            if k == kick_at:
                # out of the funnel; under pi, so the autopilot's unwrapping keeps it
                sim.air.x = sim.air.x + np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0])
            v.on_sim_datagram(sim.state_datagram(), 0.0)
            if k % sim.truth_every == 0:
                v.on_sim_datagram(sim.truth_datagram(), 0.0)
            out = v.take_outgoing()
            sent.append(out)
            answer = [d for link, d in out if link == "sim"][-1]
            sim.advance(sim.actuator_in(answer, sim.t_us()))
    finally:
        sim.close()
    return sent, v


@needs_numba
@pytest.mark.parametrize("name", ["paper_case1_inverse_law.toml", "paper_case2.toml"])
def test_vehicle_fast_path_sends_what_the_general_path_sends(name):
    s = scenario(name)
    fast, v = fly(s, 1200)
    general, w = fly(s, 1200, functional=True)
    assert isinstance(v.ctrl, CompiledPPC) and isinstance(w.ctrl, Functional)
    assert fast == general  # actuator answers, telemetry (internals included) and forwarded truth
    assert v.sim_link.fast_frames > 0 and v.counters == w.counters


@needs_numba
def test_vehicle_fast_path_faults_as_the_general_path_does():
    s = scenario("paper_case1_inverse_law.toml")
    fast, v = fly(s, 3100, kick_at=3000)  # the yaw funnel is about 1.1 rad wide by then
    general, w = fly(s, 3100, functional=True, kick_at=3000)
    assert v.counters["controller_fault"] == 1 and v.active == "baseline"
    assert fast == general and v.counters == w.counters


def test_vehicle_unwraps_as_unwrap_angle_does():
    from sitl.frames import unwrap_angle, wrap_pi

    s = load_scenario(CONFIGS / "paper_case1_inverse_law.toml")
    v = Vehicle(s, s.autopilot)
    rng = np.random.default_rng(5)
    truth = np.array([3.0, -3.0, 0.5])
    expected = None
    for k in range(3000):
        truth = truth + rng.uniform(-3.0, 3.0, 3)  # big steps, across the +-pi cut on every axis
        wrapped = [wrap_pi(a) for a in truth]
        v.on_sim_state(k * 1e-3, wrapped, (0.0, 0.0, 0.0), 0.0)
        expected = (
            np.array(wrapped) if expected is None else np.array([unwrap_angle(p, a) for p, a in zip(expected, wrapped)])
        )
        assert v.euler.tobytes() == expected.tobytes(), k
    with pytest.raises(ValueError, match="angles must be finite"):
        v.on_sim_state(3.0, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    # exactly half a turn: -pi and +pi are the same angle, and the unwrapped one is +pi
    w = Vehicle(s, s.autopilot)
    w.on_sim_state(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    w.on_sim_state(0.001, (-math.pi, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    assert w.euler[0] == unwrap_angle(0.0, -math.pi) == math.pi


def test_without_numba_the_vehicle_flies_the_numpy_law(monkeypatch):
    from ppc_mav.control.ppc import PPCController

    monkeypatch.setattr(kernels, "numba", None)
    s = scenario("paper_case1_inverse_law.toml")
    sent, v = fly(s, 300)
    assert isinstance(v.ctrl, PPCController) and v.active == "ppc"
    assert v.counters["controller_fault"] == 0 and np.all(np.isfinite(v.outputs))
    assert v.sim_link.fast_frames > 0


def per_link(s, steps, answer_at_once):
    """Each link's frames, in order, flying the SITL in memory; the lockstep answer
    handed over at once (as the autopilot process takes it) or through the outgoing frames."""
    v = Vehicle(s, s.autopilot)
    sim = Sitl(s, s.sitl, 0, 0, s.autopilot.system_id)
    frames = {}
    try:
        for k in range(steps):
            handed = []
            v.on_sim_datagram(sim.state_datagram(), 0.0, handed.append if answer_at_once else None)
            if k % sim.truth_every == 0:
                v.on_sim_datagram(sim.truth_datagram(), 0.0, handed.append if answer_at_once else None)
            out = v.take_outgoing() + [("sim", d) for d in handed]
            for link, d in out:
                frames.setdefault(link, []).append(d)
            sim.advance(sim.actuator_in(frames["sim"][-1], sim.t_us()))
    finally:
        sim.close()
    return frames, v.counters


@pytest.mark.parametrize("name", ["paper_case1_inverse_law.toml", "quad_x_ppc.toml"])
def test_the_answer_handed_over_at_once_changes_no_links_frames(name):
    s = scenario(name)
    at_once, counted = per_link(s, 1500, True)
    queued, counted_queued = per_link(s, 1500, False)
    assert at_once == queued and counted == counted_queued
    assert len(at_once["sim"]) == 1500 and at_once["gcs"]  # every step answered; the telemetry and truth went too
