"""The vehicle: a sans-I/O state machine that a PX4-minded ground tool accepts.

This is the facade that wires the vehicle's modules (docs/vehicle-modules.md)
on the simulation clock: :mod:`.handlers` (the MAVLink receiver),
:mod:`.commander` (arming, modes, failsafes), :mod:`.reference` (the
attitude-only modes' reference), :mod:`.attitude` (the paper's law, the
baseline as fallback) and :mod:`.telemetry` (the builders). They talk in the
records of :mod:`.topics`; the facade keeps the codecs, the SITL link and the
wall tick, and carries out what the modules return (``_apply``).

Inputs are datagrams (from a ground link or from the SITL) with the wall time
they arrived; outputs are pulled with :meth:`Vehicle.take_outgoing` as
``(link, bytes)`` pairs, ``link`` one of ``"gcs"``, ``"api"`` or ``"sim"``.
Everything that has a time -- the control step, the setpoint timeout, the
telemetry schedule -- runs on the simulation clock carried by the SITL's state
messages. The only wall-clock duty is noticing that those messages stopped.

Identity: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, component 1, PX4's
custom-mode encoding (see :mod:`.modes`). Modes: STABILIZED (level, hold
yaw), OFFBOARD (SET_ATTITUDE_TARGET), AUTO.LOITER (HOLD: level, hold yaw; the
setpoint-loss failsafe goes here), AUTO.MISSION (fly the scenario's own
reference, from the moment the mode is entered).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter, deque

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.frames import (
    SINGULARITY_TOLERANCE_RAD,
    body_rates_to_euler_rates,
    unwrap_angle,
    wrap_pi,
)

from .. import kernels
from ..config.loader import ConfigError
from ..config.registry import PluginError
from ..mavlink.codec import Codec
from ..mavlink.fastcodec import ATTITUDE, CARRIED, LOCAL_POSITION_NED, SYSTEM_TIME, LockstepCodec
from ..mavlink.signing import StreamStore, Verifier, load_key
from ..mavlink.wire import HIL_GPS, HIL_SENSOR, TRUTH_COMPONENT, sim_time_s
from . import ctrlparams, estimator, handlers, modes, position_loop, position_telemetry, telemetry
from .attitude import FALLBACK_BASELINE, AttitudeControl
from .commander import Commander
from .config import AutopilotConfig
from .flightlog import FlightLog
from .handlers import PARAM_STREAM_BURST, PARAM_STREAM_HZ, Ground
from .land_detector import LandDetectorParams, landed_state
from .logger import SDLOG_MODE_SPEC
from .mission_protocol import MissionServer
from .mixer import QuadMixer, RigMixer
from .navigator import NavigatorParams
from .params import INT32, REAL32, ParamSpec, ParamTable
from .posctl import PositionControlParams
from .position_loop import PositionLoop
from .position_state import STREAMS as POSITION_STREAMS
from .position_state import PositionState
from .position_state import default_intervals as position_intervals
from .reference import POSITION, AttitudeReference
from .telemetry import MSG, Schedule, default_intervals, statustext_chunks
from .topics import ArmingChange, MavlinkLog, ModeChange, PreflightState, VehicleLocalPosition

M = mavlink
MISSION = modes.MODES["AUTO.MISSION"]
OFFBOARD = modes.MODES["OFFBOARD"]
TAKEOFF, HOLD = modes.MODES["AUTO.TAKEOFF"], modes.MODES["AUTO.LOITER"]
#: the position loop's rate on the simulation clock (PX4 runs it at the local position's rate)
POSITION_RATE_HZ = 100.0
NEW_SESSION_START_US = 1_000_000  # a lost SITL whose clock comes back below this (us) restarted
SANE_STATE = 1e4  # |angle| (rad) or |rate| (rad/s) beyond this is garbage, not a state
#: the signing rejection kinds (ppc_mav.mavlink.signing.Verifier) as the STATUSTEXT names them
SIGNING_LABEL = {
    "unsigned": "unsigned",
    "bad_signature": "badsig",
    "replay": "replay",
    "mavlink1": "v1",
    "stale_timestamp": "stale",
    "malformed": "malformed",
    "empty": "empty",
}


POSITION_STREAMS_IDS = frozenset(POSITION_STREAMS.values())


def _measured_state():
    """:func:`~ppc_mav.kernels.controller.measured_state`, compiled or loaded
    from the cache now (one call on a zero state), or None without numba."""
    if not kernels.available():
        return None
    from ..kernels.controller import measured_state

    measured_state(np.zeros(3), True, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.empty(9))
    return measured_state


class Vehicle:
    """See the module docstring. ``scenario`` gives the controller and model."""

    def __init__(self, scenario, cfg: AutopilotConfig):
        self.scenario = scenario
        self.cfg = cfg
        self.sysid = cfg.system_id
        key = load_key(cfg.signing_key_file) if cfg.signing_key_file else None
        store = (
            StreamStore(cfg.signing_streams_file or f"{cfg.signing_key_file}.sys{cfg.system_id}.streams")
            if key
            else None
        )
        verifier = Verifier(key, require=cfg.signing_required, store=store) if key else None
        # Ground links are signed when a key is given; the SITL link (loopback,
        # its own process pair) has its own codec and is not.
        self.codec = Codec(cfg.system_id, M.MAV_COMP_ID_AUTOPILOT1, verifier=verifier, sign_key=key)
        self.sim_codec = Codec(cfg.system_id, M.MAV_COMP_ID_AUTOPILOT1)
        # with a key, the SITL's ground truth is signed again before it goes out: nothing on a
        # signed ground link is unsigned (it keeps the SITL's component id)
        self.truth_codec = Codec(cfg.system_id, TRUTH_COMPONENT, sign_key=key) if key else None
        self.sim_link = LockstepCodec(self.sim_codec)  # its state and actuator messages without pymavlink objects
        # the truth datagrams go on as they came, unless they are signed again: then they are decoded
        self._carried = CARRIED if self.truth_codec is None else None
        self.mav = self.codec.mav
        self.ground_frames = LockstepCodec(self.codec)  # the ground links' frames, without pymavlink's packing
        self.model = scenario.make_model()
        if self.model.order != 2 or self.model.width != 3:
            raise ValueError("the autopilot flies attitude models: order 2, width 3")
        self.kind = scenario.controller_kind
        ctrl_params = scenario.controller_params
        try:
            self.attitude = AttitudeControl(
                self.kind, ctrl_params, ctrl_params if self.kind == "baseline" else FALLBACK_BASELINE, self.model
            )
        except PluginError as exc:  # a user's controller that does not fit: the key that names it
            raise ConfigError(f"{scenario.source}: [controller.kind] {exc}") from None
        self.airframe = scenario.sitl.airframe
        quad = self.airframe == "quadrotor"
        #: the multicopter's PX4 parameter groups (navigator, position controller, land detector) with
        #: PX4's defaults; the rig, which cannot translate, has none of them
        self._mc_defaults = (NavigatorParams(), PositionControlParams(), LandDetectorParams()) if quad else None
        self.params = ParamTable(self._param_specs(), on_change=self._param_changed)
        # the onboard ULog and the log protocol (PX4's logger and mavlink_log_handler)
        self.flight_log = FlightLog(
            cfg.log_dir,
            self.params["SDLOG_MODE"],
            self.model.order,
            self.model.width,
            self.params.values,
            dict(self.params.values),  # the defaults: nothing is set yet
            cfg.system_id,
            info={"scenario": scenario.run.name},
            position=quad,
        )
        self.counters = Counter()
        self.commander = Commander(
            self.params, self.airframe, cfg.setpoint_min_rate_hz, cfg.offboard_stream_s, self.counters
        )
        self._boot_home = self.commander.home  # until the GNSS gives the real one
        self._estimated_home = None  # the estimator's last home (coordinates from the GNSS), None before
        self.position_loop = PositionLoop(*self._mc_defaults, self.commander.home) if quad else None
        self.mission = MissionServer()
        self.mission.link = "gcs"  # where its unprompted messages (request retries) go: the last asker
        self.next_position_t = 0.0  # sim time the position loop is next due, s
        self._ref_mode = None  # the reference's mode last step (reference.POSITION under the position loop)
        self._lpos: VehicleLocalPosition | None = None
        self.mixer = QuadMixer(scenario.sitl.quadrotor) if self.airframe == "quadrotor" else RigMixer()
        self.outputs = np.zeros(self.mixer.outputs)
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        has_position = self.airframe == "quadrotor"
        #: GNSS, baro, the estimate, home and the battery (the rig has none of them)
        self.position_state = PositionState(has_position)
        self.schedule = Schedule(
            default_intervals(cfg.rates, has_position=has_position) | position_intervals(cfg.rates, has_position)
        )
        self.reference = AttitudeReference(scenario.reference, cfg.ref_filter_rad_s)
        self.outgoing: list[tuple[str, bytes]] = []
        # vehicle state
        self.t = None  # simulation time of the last state, s
        self.t_wall = None  # wall time it arrived
        self.euler = np.zeros(3)  # unwrapped
        self.euler_rates = np.zeros(3)
        self.body_rates = np.zeros(3)
        self._x6 = np.zeros(6)  # the law's measurement [euler; euler_rates] of the last state
        self._stepped = (False, None)  # armed, and the control step's thrust, of the last state
        self._measured = _measured_state()  # compiled (loaded now), or None: the plain path
        self.ref = np.zeros((3, 3))  # [yd, yd', yd''] of the current step
        self.sim_lost_announced = False
        self.sim_fault: str | None = None  # the SITL reported its physics broken (diverged)
        self.sim_sessions = 0  # SITL sessions seen: a restarted SITL starts its clock at 0 again
        #: who may be the SITL, asked when the link comes back or a new session starts: a reason
        #: to refuse or None. The process wires in what the machine can verify (the port's owner).
        self.check_sim_peer = lambda: None
        self._peer_refused: str | None = None
        self.last_wall_heartbeat = -math.inf
        self._last_warning: dict[str, float] = {}
        self.last_stamp = None  # time_usec of the last state answered
        self.last_actuator = None
        self.config_problem: str | None = None  # a broken rule between controller parameters
        self.sim_steps_s: deque = deque(maxlen=32)  # recent steps of the SITL's clock, s
        self.sim_position_states = 0  # SITL states with LOCAL_POSITION_NED: only the quadrotor sends it
        self._signing_kinds_reported: set[str] = set()
        self.ground = Ground(
            sysid=self.sysid,
            mav=self.mav,
            commander=self.commander,
            params=self.params,
            schedule=self.schedule,
            counters=self.counters,
            send=self._send,
            apply=self._apply,
            warn=self._warn,
            now=lambda: self.t,
            preflight=self._preflight,
            one_off=self._one_off,
            position_loop=self.position_loop,
            local_position=lambda: self.local_position,
            mission=self.mission,
            logs=self.flight_log,
        )

    # ------------------------------------------------------------------ params
    def _param_specs(self) -> list[ParamSpec]:
        specs = [
            ParamSpec("MAV_SYS_ID", INT32, self.sysid, 1, 250, "MAVLink system id (read only here)"),
            ParamSpec(
                "PPC_CTRL",
                INT32,
                0 if self.kind != "baseline" else 1,
                0,
                1,
                "attitude law from the next arming: 0 the scenario's (PPC, or its own), 1 baseline PID",
            ),
            ParamSpec("PPC_RATE_HZ", REAL32, self.scenario.run.control_rate_hz, 1.0, 10000.0, "control rate", "Hz"),
            ParamSpec(
                "COM_OF_LOSS_T",
                REAL32,
                self.cfg.offboard_loss_timeout_s,
                0.05,
                60.0,
                "offboard setpoint loss timeout",
                "s",
            ),
            ParamSpec(
                "COM_DL_LOSS_T",
                REAL32,
                self.cfg.gcs_loss_timeout_s,
                0.5,
                300.0,
                "ground-station heartbeat loss timeout",
                "s",
            ),
            ParamSpec(
                "NAV_DLL_ACT",
                INT32,
                self.cfg.gcs_loss_action,
                0,
                1,
                "ground-station loss action: 0 warn only (PX4's default), 1 HOLD",
            ),
            ParamSpec(
                "SIM_LOSS_ACT",
                INT32,
                self.cfg.sim_loss_action,
                0,
                2,
                "SITL link lost while armed: 0 warn only, 1 HOLD, 2 disarm",
            ),
            ParamSpec(
                "REF_FILT_W", REAL32, self.cfg.ref_filter_rad_s, 0.1, 500.0, "setpoint filter bandwidth", "rad/s"
            ),
            dataclasses.replace(SDLOG_MODE_SPEC, default=self.cfg.sdlog_mode),
        ]
        if self.kind == "ppc":
            specs += ctrlparams.ppc_specs(self.attitude.ctrl_params)
        specs += ctrlparams.baseline_specs(self.attitude.baseline_params)
        if self._mc_defaults is not None:
            specs += position_loop.param_specs(*self._mc_defaults, ParamSpec, REAL32)
            # EKF2's GNSS checks (the rig has no GNSS)
            specs += estimator.param_specs(estimator.EstimatorParams(), ParamSpec, REAL32, INT32)
        return specs

    def _param_changed(self, name: str, value) -> None:
        """Apply a parameter live; ValueError refuses it (the table rolls back)."""
        if name == "MAV_SYS_ID":
            raise ValueError("the system id is fixed for the life of the process")
        if name == "REF_FILT_W":
            self.reference.filter.bandwidth = float(value)
        elif name == "PPC_CTRL":
            if value == 0 and self.kind == "baseline":
                raise ValueError("this scenario has no PPC configuration")
        elif (name.startswith("PPC_") and name != "PPC_RATE_HZ") or name.startswith("BL_"):
            ctrlparams.check_value(name, value)
            self._apply_controller_params()
        elif name in estimator.PARAM_NAMES:
            est = self.position_state.estimator
            est.p = estimator.params_from_values(self.params.values, est.p)
        elif self.position_loop is not None and position_loop.is_param(name) and name != "COM_DISARM_LAND":
            loop = self.position_loop
            loop.set_params(
                *position_loop.params_from_values(self.params.values, loop.nav.params, loop.pos_params, loop.ld_params)
            )
        self.flight_log.parameter(self.t or 0.0, name, value)  # kept: refusals raised above

    def _apply_controller_params(self) -> None:
        """Rebuild the controllers from the whole parameter table.

        A table that breaks a rule between parameters (rho_inf above rho0, a
        not below b) is refused while armed -- the law in flight must stay
        valid -- and kept while disarmed, with arming refused until it is
        consistent again: a parameter file then loads in any order, as on
        PX4, where such rules are pre-arm checks."""
        values = self.params.values
        problem = ctrlparams.inconsistency(values) if self.kind == "ppc" else None
        ppc = base = None
        if problem is None:
            try:
                ppc = ctrlparams.ppc_from_values(self.ctrl_params, values) if self.kind == "ppc" else None
                base = ctrlparams.baseline_from_values(self.attitude.baseline_params, values)
            except ValueError as exc:
                problem = str(exc)
        if problem is not None:
            if self.armed:
                raise ValueError(problem)
            self.config_problem = problem
            self._warn("config", f"{problem}: arming refused"[:50])
            return
        self.config_problem = None
        self.attitude.set_params(ppc, base)

    # the attitude controller's state, as the tests and tools read it
    ctrl_params = property(lambda self: self.attitude.ctrl_params)
    controllers = property(lambda self: self.attitude.controllers)
    ctrl = property(lambda self: self.attitude.ctrl)
    active = property(lambda self: self.attitude.active)
    u = property(lambda self: self.attitude.u)
    diag = property(lambda self: self.attitude.diag)

    # ------------------------------------------------------------------ output
    def _send(self, link: str, msg) -> None:
        self.outgoing.append((link, self.ground_frames.encode_message(msg)))

    def _broadcast(self, msg) -> None:
        frame = self.ground_frames.encode_message(msg)
        self.outgoing.append(("gcs", frame))
        self.outgoing.append(("api", frame))

    def take_outgoing(self) -> list[tuple[str, bytes]]:
        out, self.outgoing = self.outgoing, []
        return out

    def close(self) -> None:
        """The end of the process: the onboard log is closed cleanly (its last samples, a sync)."""
        self.flight_log.close()

    def _say(self, log) -> None:
        """A module's :class:`~.topics.MavlinkLog` (None: nothing to say) as a STATUSTEXT."""
        if log is None:
            return
        if log.counter:
            self.counters[log.counter] += 1
        self.statustext(log.severity, log.text)

    def statustext(self, severity: int, text: str) -> None:
        self.flight_log.statustext(self.t or 0.0, severity, text)
        for chunk in statustext_chunks(text):
            self._broadcast(self.mav.statustext_encode(severity, chunk))

    # ------------------------------------------------------------------ ground links
    def on_ground_datagram(self, link: str, data: bytes, now_wall: float) -> None:
        before = self.codec.rejected["signing"]
        msgs = self.codec.parse_datagram(data)
        if self.codec.rejected["signing"] > before:
            self._report_signing()
        for msg in msgs:
            try:
                handlers.handle(self.ground, link, msg)
            except Exception as exc:  # a handler bug must not take the vehicle down
                self.counters[f"handler_error:{msg.get_type()}"] += 1
                self.statustext(M.MAV_SEVERITY_ERROR, f"handler error {msg.get_type()}: {type(exc).__name__}")
        if self.param_lists:
            self.pump_params(now_wall)
        self.pump_logs(now_wall)

    def pump_logs(self, now_wall: float) -> None:
        """The log protocol's answers due now (paced in :mod:`.flightlog`)."""
        for link, msg in self.flight_log.pump(now_wall):
            self._send(link, msg)

    def shed(self, what: str, n: int = 1) -> None:
        self.ground.shed(what, n)

    def pump_params(self, now_wall: float) -> None:
        """Stream the parameter lists asked for, at most PARAM_STREAM_HZ per
        link (as PX4 and ArduPilot pace a parameter download to the link),
        so that no request, however often repeated, costs more than that."""
        for link, job in list(self.param_lists.items()):
            index, tokens, last = job
            if last is not None:
                tokens = min(float(PARAM_STREAM_BURST), tokens + max(0.0, now_wall - last) * PARAM_STREAM_HZ)
            n = min(int(tokens), len(self.params) - index)
            for spec in self.params.specs[index : index + n]:
                self._send(link, self.params.value_message(self.mav, spec.name))
            index += n
            if index >= len(self.params):
                del self.param_lists[link]
            else:
                self.param_lists[link] = [index, tokens - n, now_wall]

    def _report_signing(self) -> None:
        """Signing rejections by kind, in STATUSTEXTs of at most 50
        characters: at most every 5 s, and at once when a kind appears that
        was not reported before."""
        kinds = self.codec.verifier.rejected
        new = set(kinds) - self._signing_kinds_reported
        if new:
            self._signing_kinds_reported |= new
            self._last_warning.pop("signing", None)
        now = self.t if self.t is not None else 0.0
        last = self._last_warning.get("signing")
        if last is not None and now - last < 5.0:
            return
        self._last_warning["signing"] = now
        prefix = line = "sig rejected:"
        for label, n in sorted((SIGNING_LABEL.get(kind, kind), n) for kind, n in kinds.items()):
            item = f" {label} {n}"
            if len(line) + len(item) > 50:
                self.statustext(M.MAV_SEVERITY_WARNING, line)
                line = prefix
            line += item
        self.statustext(M.MAV_SEVERITY_WARNING, line)

    def _one_off(self, mid: int):
        """The message REQUEST_MESSAGE (or a command answered by one) asks for, None if not offered."""
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position()
        if (mid in MSG.values() or mid in POSITION_STREAMS.values()) and self.t is not None:
            return self._stream_message(mid)
        return None

    def _preflight(self) -> PreflightState:
        """What the commander's checks read, gathered now from the SITL link and the parameters."""
        steps = [d for d in self.sim_steps_s if d > 0.0]
        finite = bool(np.all(np.isfinite(self.euler)) and np.all(np.isfinite(self.euler_rates)))
        lpos, est = self.local_position, self.position_state.estimator
        sp = self.ground.trajectory_setpoint if self.ground.offboard_position else None
        return PreflightState(
            timestamp_s=self.t,
            sim_link_lost=self.sim_lost_announced,
            sim_fault=self.sim_fault,
            attitude_finite=finite,
            pitch_rad=wrap_pi(self.euler[1]) if finite else math.nan,
            config_problem=self.config_problem,
            sitl_has_position=self.sim_position_states > 0,
            sim_rate_hz=1.0 / min(steps) if steps else None,
            local_position_valid=lpos is not None and lpos.xy_valid,
            local_velocity_valid=lpos is not None and lpos.v_xy_valid,
            local_alt_valid=lpos is not None and lpos.z_valid,
            global_position_valid=lpos is not None and est.global_position is not None,
            home_valid=lpos is not None and est.home is not None,
            mission_available=self.position_loop is not None and bool(self.position_loop.nav.mission),
            offboard_position=sp is not None and any(math.isfinite(v) for v in sp.position_ned_m),
            offboard_velocity=sp is not None and any(math.isfinite(v) for v in sp.velocity_ned_m_s),
        )

    def arm_blocker(self) -> str | None:
        return self.commander.arm_blocker(self._preflight())

    def prearm_failure(self) -> str | None:
        return self.commander.prearm_failure(self._preflight())

    # the commander's state, as the tests and tools read it
    armed = property(lambda self: self.commander.armed)
    mode = property(lambda self: self.commander.mode)
    gcs_seen = property(lambda self: self.commander.gcs_seen)
    gcs_lost = property(lambda self: self.commander.gcs_lost)
    setpoint_times = property(lambda self: self.commander.setpoint_times)
    # the receiver's state, as the tests and tools read it
    param_lists = property(lambda self: self.ground.param_lists)

    @property
    def setpoint(self):
        """The last accepted SET_ATTITUDE_TARGET (:class:`~.setpoint.Setpoint`), None before one."""
        return self.ground.setpoint

    @setpoint.setter
    def setpoint(self, value) -> None:
        self.ground.setpoint = value

    def arm(self, arm: bool, force: bool = False) -> tuple[bool, str]:
        return handlers.arm(self.ground, arm, force)

    def _arming_changed(self, event: ArmingChange) -> str | None:
        """Engage the law for an arming (its refusal, when it cannot start: the arming is undone) or release it."""
        if event.armed:
            try:
                # PPC_CTRL picks the law for the flight; it takes effect at arming
                law = self.kind if self.params["PPC_CTRL"] == 0 else "baseline"
                self.attitude.engage(law, self.t, self._x(), self._reference())
            except ValueError as exc:
                self.commander.cancel_arming()
                return f"PreArm: {exc}"[:50]
            self.reference.start(self.euler[2])
            self._take_home(self.position_state.arm())  # PX4: home where the vehicle arms
            if self.position_loop is not None:
                self.position_loop.reset()
                self.next_position_t = 0.0
                if self._position_controlled():
                    self.position_loop.start(self.mode, self.local_position or self._still())
        else:
            self.attitude.disengage()
        self._say(self.flight_log.arming(self.t or 0.0, event.armed))
        self._heartbeat_now()
        return None

    def _mode_changed(self, change: ModeChange) -> None:
        """The commander entered a mode: its behaviour starts from here (the
        position loop's, when it flies the mode), the reference with it, and the funnel."""
        if self.t is not None:
            if self.armed and self._position_controlled():
                self.position_loop.start(change.current, self.local_position or self._still())
            self._restart_reference()
        self.flight_log.mode(self.t or 0.0, change.current)
        self._heartbeat_now()

    def _restart_reference(self) -> None:
        """The reference starts again from where it was (a new mode, or the
        position loop taking over or giving back a mode), the funnel with it."""
        now = self._reference_mode()
        previous = self._ref_mode if self._ref_mode is not None else now
        self.reference.mode_changed(previous, now, self.t, self.euler[2])
        self._ref_mode = now
        if self.armed:
            self._say(self.attitude.restart_funnel(self.t, self._x(), self._reference()))

    def _position_controlled(self) -> bool:
        """The current mode is flown by the position loop (the quadrotor's; see :mod:`.position_loop`)."""
        loop = self.position_loop
        return loop is not None and loop.flies(self.commander.mode, self.ground.offboard_position)

    def _reference_mode(self) -> int:
        return POSITION if self._position_controlled() else self.commander.mode

    @property
    def local_position(self) -> VehicleLocalPosition | None:
        """PX4's ``vehicle_local_position`` of the last SITL state: NED position
        (m) and velocity (m/s) from the SITL's LOCAL_POSITION_NED, the heading
        (rad, wrapped); None on the rig, which sends none, and before the
        first. Built once per state, when first asked for."""
        if self.sim_position_states == 0 or self.t is None:
            return None
        # the estimator's record: the same state, with PX4's validity flags
        # (xy only once the GNSS has passed its checks, z from the first baro sample)
        return self.position_state.estimator.local

    def _still(self) -> VehicleLocalPosition:
        """At the origin, at rest: before the SITL has sent a position."""
        return VehicleLocalPosition(
            self.t or 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), heading_rad=wrap_pi(float(self.euler[2]))
        )

    def _apply(self, events) -> str | None:
        """Carry out a module's decisions, in their order; the refusal of an arming, if any."""
        refused = None
        for event in events:
            kind = type(event)
            if kind is MavlinkLog:
                self._say(event)
            elif kind is ModeChange:
                self._mode_changed(event)
            elif kind is ArmingChange:
                refused = self._arming_changed(event) or refused
            else:
                raise TypeError(f"no action for {kind.__name__}")
        return refused

    # ------------------------------------------------------------------ setpoints
    def _warn(self, key: str, text: str, every_s: float = 1.0) -> None:
        """A STATUSTEXT warning, at most once per ``every_s`` of simulation
        time per kind, so a flood of bad input cannot flood the link."""
        now = self.t if self.t is not None else 0.0
        last = self._last_warning.get(key)
        if last is None or now - last >= every_s:
            self._last_warning[key] = now
            self.statustext(M.MAV_SEVERITY_WARNING, text)

    # ------------------------------------------------------------------ the control step
    def _x(self) -> np.ndarray:
        """The controller's measurement [angles; their rates], (2, 3), rad and rad/s (a new array)."""
        return np.array([self.euler, self.euler_rates])

    def _reference(self) -> np.ndarray:
        """[yd, yd', yd''] for the current mode (rad), computed now; the
        control step and the telemetry of a step share ``self.ref``."""
        mode = self._ref_mode if self._ref_mode is not None else self._reference_mode()  # kept by each step
        return self.reference.derivatives(mode, self.t)

    def on_sim_state(self, t: float, euler, body_rates, now_wall: float, streams: bool = True) -> np.ndarray:
        """One state from the SITL at simulation time ``t``; returns the
        actuator outputs for it (the rig's torques or the quadrotor's motor
        commands; zeros when disarmed). ``streams`` False: what does not make
        the outputs (the onboard log's records, the battery, the mission
        upload's clock, the telemetry due) is left to the caller
        (:meth:`_after_outputs`), after the answer."""
        e, w = euler, body_rates
        values = (float(e[0]), float(e[1]), float(e[2]), float(w[0]), float(w[1]), float(w[2]))
        return self._on_state(t, values, now_wall, streams)

    def _on_state(self, t: float, values: tuple, now_wall: float, streams: bool) -> np.ndarray:
        """:meth:`on_sim_state` of ``values``, ATTITUDE's six as floats (roll,
        pitch, yaw, rad; body rates, rad/s)."""
        first = self.t is None
        dt = 0.0 if first else max(t - self.t, 0.0)
        self.sim_steps_s.append(dt)
        # one array: the state the law reads (euler, euler_rates), then the body rates
        measured = np.empty(9)
        if self._measured is None or self._measured(self.euler, first, *values, measured):
            # no numba, or a value the compiled path leaves to the plain one (not finite, gimbal lock)
            measured[:] = self._measure_plain(first, values)
        self._x6 = measured[:6]
        self.euler, self.euler_rates, self.body_rates = measured[:3], measured[3:6], measured[6:]
        self.t, self.t_wall = t, now_wall
        if self.sim_lost_announced:
            self.sim_lost_announced = False
            if not first:
                self.statustext(M.MAV_SEVERITY_NOTICE, "SITL link regained")
        if first:
            self.sim_sessions += 1
            self.reference.start(self.euler[2])
            if self.sim_sessions == 1:
                self._say(self.flight_log.boot(t, self.mode))
                self._autostart()
        self._update_reference(dt)
        self.ref = self._reference()  # once per step: the law and the telemetry read it
        att = self.attitude
        armed = self.commander.armed
        self._stepped = (armed, None)  # armed, and the control step's thrust when this state had one
        if armed and att.due(t):
            log = att.step_hot(t, self._x6, self.ref, self.params["PPC_RATE_HZ"])
            if log is not None:
                self._say(log)
            thrust = self._thrust()
            self._stepped = (armed, thrust)
            self.outputs = self.mixer.mix(att.u, thrust)
        elif not armed:
            att.u = np.zeros(3)
            self.outputs = np.zeros(self.mixer.outputs)
        if streams:
            self._after_outputs(t)
        return self.outputs

    def _after_outputs(self, t: float) -> None:
        """The rest of a state's step once its outputs are made (and answered):
        the control step's log record, the battery, the mission upload's
        clock, the telemetry due. None of it changes the outputs."""
        armed, thrust = self._stepped
        if thrust is not None and self.flight_log.logging:
            att = self.attitude
            diag = att.diag if att.active == "ppc" else None
            self.flight_log.control_step(t, self._x(), self.ref[0], att.u, diag, self.body_rates, self.outputs, thrust)
        if self.position_state.battery is not None:
            self.position_state.on_step(t, self.outputs, armed)
        if t >= self.flight_log.logger.position_due:  # inf unless a vehicle with a position is logging
            self._log_position(t)
        if (
            self.mission._upload is not None
        ):  # (.uploading, inlined on the hot path) an item request unanswered: asked again, or the upload given up
            self.mission.on_tick(t)
            for msg in self.mission.take_outgoing():
                self._send(self.mission.link, msg)
        self._streams(t)

    def _streams(self, t: float) -> None:
        """The telemetry streams due at ``t``, of the state just taken."""
        for mid in self.schedule.take_due(t):
            msg = self._stream_message(mid)
            if msg is not None:
                self._broadcast(msg)
            if mid == MSG["NAMED_VALUE_FLOAT"]:
                att = self.attitude
                ppc_active = self.armed and att.active == "ppc"
                saturation = att.ctrl_params.saturation if ppc_active else None  # a baseline scenario has none
                for msg in telemetry.headlines(t, ppc_active, att.diag, saturation):
                    self._broadcast(msg)

    # ------------------------------------------------------------------ the SITL link
    def _measure_plain(self, first: bool, values: tuple) -> tuple:
        """``measured_state`` without numba: the angles of ``values`` unwrapped
        against the last state's (raising, saying which, when one is not
        finite), their Euler rates, then the body rates; nine floats."""
        angles, rates = values[:3], values[3:]
        if not first:
            angles = tuple(unwrap_angle(prev, a) for prev, a in zip(self.euler.tolist(), angles))
        return angles + self._euler_rates(angles, rates) + rates

    def _euler_rates(self, angles, rates) -> tuple[float, float, float]:
        """Euler-angle rates of a state; at pitch +-90 deg (gimbal lock) they
        are undefined, so they are taken just short of it and the state
        counted: the loop goes on (the law may fault and hand over to the
        baseline) instead of the process failing."""
        try:
            return body_rates_to_euler_rates(angles, rates)
        except ValueError:
            self.counters["sim_state:gimbal_lock"] += 1
            pitch = angles[1]
            lock = math.pi / 2 + math.pi * math.floor((pitch - math.pi / 2) / math.pi + 0.5)
            side = 1.0 if pitch >= lock else -1.0
            return body_rates_to_euler_rates((angles[0], lock + side * 4 * SINGULARITY_TOLERANCE_RAD, angles[2]), rates)

    def on_sim_datagram(self, data: bytes, now_wall: float, answer=None) -> None:
        """State from the SITL: ATTITUDE and SYSTEM_TIME (the step's time in
        microseconds, in time_unix_usec) in one datagram; ground truth in
        datagrams of its own, forwarded unchanged to the ground-station link.
        Answers with HIL_ACTUATOR_CONTROLS stamped with the state's time: in
        the outgoing ``"sim"`` frames, or, with ``answer`` (a function of the
        frame), handed to it as soon as it is made, before the step's
        telemetry is built (the SITL waits for the answer, not for that)."""
        send = answer if answer is not None else self._queue_answer
        frames, others = self.sim_link.parse_datagram(data, self._carried)
        if (
            (frames[0].src_component == TRUTH_COMPONENT if frames else others)  # a state's first frame is not
            and all(f.src_component == TRUTH_COMPONENT for f in frames)
            and all(m.get_srcComponent() == TRUTH_COMPONENT for m in others)
        ):
            if self.truth_codec is None:
                self.outgoing.append(("gcs", bytes(data)))
            elif not frames:  # the truth kinds are not lockstep frames: all of it is in ``others``
                self.outgoing.append(("gcs", b"".join(self.truth_codec.encode(m) for m in others)))
            return
        if others:
            self._sim_messages(others)
        att = stamp = local = None
        sensors = []
        for f in frames:
            kind = f.msgid
            if kind == ATTITUDE:
                att = f.fields
            elif kind == SYSTEM_TIME:
                stamp = f.fields[0]  # time_unix_usec
            elif kind == LOCAL_POSITION_NED:
                self.sim_position_states += 1
                local = f.fields
                self.position = np.array(f.fields[1:4])
                self.velocity = np.array(f.fields[4:7])
            elif kind == HIL_GPS or kind == HIL_SENSOR:
                sensors.append(f)
        if att is None or stamp is None:
            self.counters["sim_rejected:incomplete"] += 1
            return
        values = att[1:7]  # roll, pitch, yaw, rollspeed, pitchspeed, yawspeed
        # float32 fields: their sum cannot overflow, so it is finite exactly when all are
        if not math.isfinite(sum(values)):
            self.counters["sim_rejected:not_finite"] += 1
            return
        if max(map(abs, values)) > SANE_STATE:
            self.counters["sim_rejected:out_of_range"] += 1
            return
        if stamp == self.last_stamp and self.last_actuator is not None:
            # The SITL repeats a state whose answer it did not get: answer
            # again, without stepping the controller twice.
            self.counters["sim_repeat"] += 1
            send(self.last_actuator)
            return
        if self.t is None or self.sim_lost_announced:
            why = self.check_sim_peer()
            if why is not None:
                self.counters["sim_rejected:peer"] += 1
                if why != self._peer_refused:  # announced, never silent; once per reason
                    self._peer_refused = why
                    self.statustext(M.MAV_SEVERITY_CRITICAL, f"SITL refused: {why}"[:50])
                return
            self._peer_refused = None
        if self.last_stamp is not None and stamp < self.last_stamp:
            if not (self.sim_lost_announced and stamp <= NEW_SESSION_START_US):
                self.counters["sim_rejected:old"] += 1
                return
            self._new_sim_session()
        t = sim_time_s(stamp)
        if local is not None:  # the estimate first: a fix is taken where this state is
            ps = self.position_state
            ps.on_state(t, local[1:4], local[4:7], wrap_pi(values[2]))
            if sensors:
                for f in sensors:
                    ps.on_sensor_frame(t, f.msgid, f.fields)
                self._take_home(ps.home)
        self._on_state(t, values, now_wall, False)
        controls = telemetry.floats(self.outputs)
        controls += [0.0] * (16 - len(controls))
        self.last_stamp = stamp
        self.last_actuator = self.sim_link.encode_hil_actuator_controls(stamp, controls, self._base_mode(), 0)
        send(self.last_actuator)
        self._after_outputs(t)

    def _queue_answer(self, frame: bytes) -> None:
        """An answer with no ``answer`` function to take it: in the outgoing frames of the SITL link."""
        self.outgoing.append(("sim", frame))

    def _new_sim_session(self) -> None:
        """The SITL was lost and its clock restarts near 0: a restarted SITL
        (a new session), not a late datagram. Everything that ran on the old
        clock is dropped and the vehicle starts over disarmed, in its boot
        mode (STABILIZED), as PX4 comes back disarmed from a simulator
        restart; autostart is for the first session only."""
        self.counters["sim_sessions:restarted"] += 1
        self._apply(self.commander.new_session())
        self.ground.trajectory_setpoint, self.ground.offboard_position = None, False
        self._ref_mode = None
        self.t = self.t_wall = None
        self.last_stamp = self.last_actuator = None
        self.sim_steps_s.clear()
        self.setpoint = None
        self.attitude.next_control_t = 0.0
        self._last_warning.clear()
        self.sim_fault = None
        self.sim_position_states = 0
        self.position_state.reset()
        self.commander.home = self._boot_home
        self._estimated_home = None
        self.schedule.due = dict.fromkeys(self.schedule.due, 0.0)
        self.schedule._update_next()
        self.statustext(M.MAV_SEVERITY_CRITICAL, "SITL restarted: new session, disarmed")

    def _sim_messages(self, msgs) -> None:
        """Besides states, the SITL sends a HEARTBEAT with MAV_STATE_EMERGENCY
        in every state once its physics diverged (it then holds the last
        finite state: a frozen vehicle that no command moves)."""
        for m in msgs:
            if m.get_type() == "HEARTBEAT" and m.system_status == M.MAV_STATE_EMERGENCY and self.sim_fault is None:
                self.sim_fault = "SITL physics diverged"
                self.counters["sim_fault:diverged"] += 1
                self.statustext(M.MAV_SEVERITY_CRITICAL, "SITL physics diverged: arming refused")
                if self.armed:
                    self._apply(self.commander.sim_loss_action())

    def _thrust(self) -> float:
        """Collective thrust (fraction of the maximum): the offboard setpoint's
        when it has one, otherwise the tilt-compensated hover thrust."""
        sp = self.setpoint
        if self._position_controlled():
            out = self.position_loop.out
            return out.thrust if out is not None else self.position_loop.pos_params.thr_min
        if self.mode == modes.MODES["OFFBOARD"] and sp is not None and sp.thrust is not None:
            return sp.thrust
        if isinstance(self.mixer, QuadMixer):
            return self.mixer.level_thrust(self.euler[0], self.euler[1])
        return 0.0

    def _autostart(self) -> None:
        target = self.cfg.autostart
        if target == "none":
            return
        ok, why = self.arm(True)
        if not ok:
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"autostart: {why}"[:50])
            return
        self._apply(self.commander.enter_mode(MISSION if target == "mission" else modes.MODES["STABILIZED"]))

    def _update_reference(self, dt: float) -> None:
        """The failsafes of the step, then the mode's reference moved on by ``dt``."""
        t = self.t
        events = self.commander.check_ground_station(t)  # in every mode, AUTO.MISSION too (PX4's COM_DLL_EXCEPT = 0)
        if events:
            self._apply(events)
        times = self.commander.setpoint_times
        events = self.commander.check_offboard(t, times[-1] if times else None)
        if events:
            self._apply(events)
        mode = self._reference_mode()
        if mode != self._ref_mode:  # the position loop took a mode over or gave it back
            self._restart_reference()
        command = None
        if mode == POSITION and self.armed:
            command = self._position_step(t)
        self.reference.update(mode, self.setpoint, self.euler, dt, command)

    def _position_step(self, t: float):
        """The position loop, at POSITION_RATE_HZ: the Euler command (rad) it gives the reference."""
        loop = self.position_loop
        if t + 1e-9 >= self.next_position_t:
            self.next_position_t = t + 1.0 / POSITION_RATE_HZ
            lpos = self.local_position or self._still()
            rates_xy = math.hypot(self.body_rates[0], self.body_rates[1])
            loop.update(t, self.commander.mode, lpos, rates_xy, self.ground.trajectory_setpoint, self.euler[:2])
            for ev in loop.nav.take_events():
                if ev.kind == "current" and self.mode == MISSION:
                    self.mission.current = ev.seq
                    self._broadcast(self.mission.mission_current())
                elif ev.kind == "reached" and self.mode == MISSION:
                    self._broadcast(position_telemetry.mission_item_reached(ev.seq))
            if self.mode == TAKEOFF and loop.takeoff_done(lpos):
                # PX4 holds at the takeoff altitude once it is reached
                loop.reposition = tuple(loop.nav.task.line.target)
                self._apply(self.commander.enter_mode(HOLD))
            self.flight_log.logger.land_detected(loop.detected)
            events = self.commander.check_landed(t, loop.detected.landed)
            if events:
                self._apply(events)
        return None if loop.out is None else np.array(loop.out.euler_rad)

    def _log_position(self, t: float) -> None:
        """The position side's records to the onboard log (its PX4 topics, at their rates)."""
        ps = self.position_state
        e = ps.estimator
        o = e.origin
        self.flight_log.logger.position_records(
            t,
            e.local,
            e.global_position,
            e.gps,
            e.air_data,
            ps.battery.status if ps.battery is not None else None,
            e.home,
            None if o is None else (o.lat0_deg, o.lon0_deg, o.alt0_m),
        )

    def on_wall_tick(self, now_wall: float) -> None:
        """Without states from the SITL the sim clock stops; say so on the wall clock."""
        if self.param_lists:
            self.pump_params(now_wall)
        self.pump_logs(now_wall)
        if self.t_wall is None or now_wall - self.t_wall < self.cfg.sim_timeout_s:
            return
        if not self.sim_lost_announced:
            self.sim_lost_announced = True
            self.last_wall_heartbeat = -math.inf
            self.statustext(M.MAV_SEVERITY_CRITICAL, "SITL link lost: no new state")
            if self.armed:
                self._apply(self.commander.sim_loss_action())
        if now_wall - self.last_wall_heartbeat >= 1.0:
            self.last_wall_heartbeat = now_wall
            self._broadcast(self._heartbeat())
            self._broadcast(self._sys_status())

    # ------------------------------------------------------------------ messages
    def _base_mode(self) -> int:
        return telemetry.base_mode(self.armed, self.mode)

    def _state_ok(self) -> bool:
        """A live, sane SITL state to fly on."""
        return self.t is not None and not self.sim_lost_announced and self.sim_fault is None

    def _heartbeat(self):
        state = telemetry.system_state(self.t is not None, self._state_ok(), self.attitude.degraded, self.armed)
        return telemetry.heartbeat(self.armed, self.mode, state)

    def _heartbeat_now(self) -> None:
        self._broadcast(self._heartbeat())

    def _sys_status(self):
        prearm_ok = self.prearm_failure() is None
        ps = self.position_state
        return telemetry.sys_status(
            self._state_ok(),
            prearm_ok,
            self.attitude.degraded,
            self.armed,
            self.codec.rejected,
            ps.sys_status_sensors(),
            ps.sys_status_battery(),
        )

    def _autopilot_version(self):
        return telemetry.autopilot_version(self.sysid)

    def _take_home(self, home) -> None:
        """The estimator's home (set at the first valid global position and at
        arming) becomes the commander's and the navigator's (where RTL
        returns); the local frame's learnt place on the Earth becomes the
        navigator's projection (mission and reposition coordinates)."""
        if home is None or home is self._estimated_home:
            return
        self._estimated_home = self.commander.home = home
        if self.position_loop is not None:
            self.position_loop.nav.home = home
            origin = self.position_state.estimator.origin
            if origin is not None:
                self.position_loop.nav.projection = origin

    def _landed_state(self):
        """MAV_LANDED_STATE: the land detector's, with the navigator's takeoff /
        landing phase, while the position loop flies (PX4); otherwise (attitude
        modes, the rig) the state-based guess of :func:`.telemetry.landed_state`."""
        loop = self.position_loop
        if loop is not None and self.armed and self._position_controlled():
            return landed_state(loop.detected, loop.nav.phase)
        return telemetry.landed_state(self.airframe, self.armed, self._local_position())

    def _home_position(self):
        """HOME_POSITION (the commander's: DO_SET_HOME moves it) once home has
        coordinates from the GNSS (PX4 sends none before); None until then, and for the rig."""
        if self._estimated_home is None:
            return None
        return position_telemetry.home_position(self.commander.home, self.t or 0.0)

    def _local_position(self) -> VehicleLocalPosition:
        """The SITL's local position for telemetry (at rest at the origin from the rig, which sends none)."""
        return self.local_position or self._still()

    def _stream_message(self, mid: int):
        t = self.t or 0.0
        if mid == MSG["HEARTBEAT"]:
            return self._heartbeat()
        if mid == MSG["SYS_STATUS"]:
            return self._sys_status()
        if mid == MSG["EXTENDED_SYS_STATE"]:
            return position_telemetry.extended_sys_state(self._landed_state())
        if mid == MSG["ATTITUDE"]:
            return telemetry.attitude(t, self.euler, self.body_rates)
        if mid == MSG["ATTITUDE_QUATERNION"]:
            return telemetry.attitude_quaternion(t, self.euler, self.body_rates)
        if mid == MSG["ATTITUDE_TARGET"]:
            sp = self.setpoint
            return telemetry.attitude_target(
                t, self.ref, sp.thrust if sp is not None and sp.thrust is not None else 0.0
            )
        if mid == MSG["ACTUATOR_OUTPUT_STATUS"]:
            return telemetry.actuator_output_status(t, self.outputs)
        if mid in POSITION_STREAMS_IDS:  # LOCAL_POSITION_NED too: only once the estimate is valid
            return self.position_state.message(mid, t, self._thrust() if self.armed else 0.0)
        if mid == MSG["DEBUG_FLOAT_ARRAY"]:
            diag = self.attitude.diag if self.armed else None
            return telemetry.internals(t, self.euler, self.euler_rates, self.ref, self.attitude.u, diag)
        if mid == MSG["SYSTEM_TIME"]:
            return telemetry.system_time(t)
        return None
