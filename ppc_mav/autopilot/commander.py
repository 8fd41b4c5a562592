"""The commander (PX4's ``commander``): arming, modes and the failsafes.

It keeps whether the vehicle is armed and which mode it flies, decides
whether an arm or a mode change may happen (the pre-arm checks read a
:class:`~.topics.PreflightState` the facade gathers), and watches the links
that keep a flight safe: the offboard setpoint stream (COM_OF_LOSS_T, and the
2 Hz minimum rate), the ground station's heartbeats (COM_DL_LOSS_T,
NAV_DLL_ACT) and the SITL link (SIM_LOSS_ACT).

It knows no controller and sends nothing: every decision comes back as a
list of records -- :class:`~.topics.MavlinkLog` (text to say),
:class:`~.topics.ModeChange` (the reference and the funnel start again),
:class:`~.topics.ArmingChange` (engage or release the law) -- which the
facade carries out in that order. Every timeout is counted by
:func:`timed_out`, on the simulation clock.
"""

from __future__ import annotations

import math
from collections import Counter, deque

from pymavlink.dialects.v20 import common as M

from sitl.geo import PX4_HOME_ALT_M, PX4_HOME_LAT_DEG, PX4_HOME_LON_DEG

from . import modes
from .topics import ArmingChange, HomePosition, MavlinkLog, ModeChange, PreflightState

HOLD = modes.MODES["AUTO.LOITER"]
OFFBOARD = modes.MODES["OFFBOARD"]
MISSION = modes.MODES["AUTO.MISSION"]
BOOT_MODE = modes.MODES["STABILIZED"]
#: arm blockers under which no mode but HOLD (the failsafe's) may be entered: there is no state to fly
NO_STATE = ("SITL link lost", "SITL physics diverged", "no state from the SITL yet")
NOTHING: tuple = ()  # "no decision": returned on the hot path without building a list

#: PX4's mode requirements for a multicopter (``ModeUtil/mode_requirements.cpp``), for the
#: modes that need more than an attitude: local_position covers PX4's relaxed form too (this
#: estimate has no eph of its own to relax). AUTO.MISSION needs them only with a mission
#: uploaded: without one it is the paper's attitude reference flight, which needs none.
_REQUIREMENTS = {
    "ALTCTL": ("local_alt",),
    "POSCTL": ("local_position", "local_alt"),
    "AUTO.TAKEOFF": ("local_position", "local_alt"),
    "AUTO.LAND": ("local_position", "local_alt"),
    "AUTO.LOITER": ("local_position", "global_position", "local_alt"),
    "AUTO.MISSION": ("local_position", "global_position", "local_alt"),
    "AUTO.RTL": ("local_position", "global_position", "local_alt", "home"),
}
REQUIREMENTS = {modes.MODES[k]: v for k, v in _REQUIREMENTS.items()}
#: each requirement: the PreflightState flag that meets it, and what PX4's mode check says when it fails
#: (``HealthAndArmingChecks/checks/modeCheck.cpp``, in its order)
REQUIREMENT_CHECKS = (
    ("local_position", "local_position_valid", "No valid local position estimate"),
    ("local_velocity", "local_velocity_valid", "No valid local velocity estimate"),
    ("global_position", "global_position_valid", "No valid global position estimate"),
    ("local_alt", "local_alt_valid", "No valid altitude estimate"),
    ("home", "home_valid", "Home position not set"),
)


def reject_text(custom: int) -> str:
    """What PX4's commander says when a mode cannot be switched to (``printRejectMode``)."""
    return f"Switching to {modes.SPOKEN.get(custom, modes.name(custom))} is currently not available"


def timed_out(now_s: float, then_s: float, timeout_s: float) -> bool:
    """More than ``timeout_s`` has passed from ``then_s`` to ``now_s``, counted
    in whole microseconds as the simulation clock ticks (PX4's hrt_abstime), so
    a state exactly ``timeout_s`` after the last message is not yet a timeout
    whatever the floats round to."""
    return round((now_s - then_s) * 1e6) > round(timeout_s * 1e6)


class Commander:
    """Arming state, mode and failsafes. ``params`` is the vehicle's parameter
    table (COM_OF_LOSS_T, COM_DL_LOSS_T, NAV_DLL_ACT, SIM_LOSS_ACT,
    PPC_RATE_HZ are read from it when needed); ``counters`` the vehicle's
    counters, where failsafes are counted."""

    def __init__(self, params, airframe: str, setpoint_min_rate_hz: float, offboard_stream_s: float, counters=None):
        self.params = params
        self.airframe = airframe
        self.setpoint_period_s = 1.0 / setpoint_min_rate_hz
        self.offboard_stream_s = offboard_stream_s
        self.counters = counters if counters is not None else Counter()
        self.armed = False
        self.mode = BOOT_MODE
        self.gcs_seen: dict[int, float] = {}  # ground-station system id -> sim time of its last heartbeat
        self.gcs_lost = False
        self.setpoint_times: deque = deque(maxlen=8)  # sim times of the last accepted offboard setpoints
        self.stream_start = None  # sim time the current unbroken setpoint stream began
        #: home: the local origin, at PX4 SITL's default coordinates until a GNSS says otherwise
        self.home = HomePosition(PX4_HOME_LAT_DEG, PX4_HOME_LON_DEG, PX4_HOME_ALT_M)
        self.landed_since: float | None = None  # sim time the land detector first said landed, armed
        self.taken_off = False  # the land detector has said "not landed" since the arming (PX4's flag)

    def new_session(self) -> list:
        """A restarted SITL: disarmed, in the boot mode, every link forgotten."""
        events = self.arm(False)[2]
        self.mode = BOOT_MODE
        self.setpoint_times.clear()
        self.stream_start = None
        self.gcs_seen = {}
        self.gcs_lost = False
        return events

    # ------------------------------------------------------------------ pre-arm checks
    def arm_blocker(self, pf: PreflightState) -> str | None:
        """What even a forced arm (param2 = 21196) cannot bypass: without a
        live, finite state and a controller its parameters can build there is
        nothing to fly. (PX4 likewise refuses a forced arm while calibrating,
        and without a simulator connection.)"""
        if pf.timestamp_s is None:
            return "no state from the SITL yet"
        if pf.sim_link_lost:
            return "SITL link lost"
        if pf.sim_fault is not None:
            return pf.sim_fault
        if not pf.attitude_finite:
            return "attitude state is not finite"
        if pf.config_problem is not None:
            return pf.config_problem
        return None

    def prearm_failure(self, pf: PreflightState) -> str | None:
        """The first failed pre-arm check, None when ready. A forced arm
        skips all but those of :meth:`arm_blocker`."""
        why = self.arm_blocker(pf)
        if why is not None:
            return why
        if pf.sitl_has_position != (self.airframe == "quadrotor"):
            return "SITL is a quadrotor, not a rig" if pf.sitl_has_position else "SITL is a rig, not a quadrotor"
        if abs(pf.pitch_rad) > math.radians(89.0) and self.airframe == "quadrotor":
            return "pitch near 90 deg: Euler rates undefined"
        why = self._rate_problem(pf.sim_rate_hz)
        if why is not None:
            return why
        # PX4: a mode that cannot run is an arming check failure in that mode
        return self.mode_cannot_run(self.mode, pf)

    def mode_cannot_run(self, custom: int, pf: PreflightState) -> str | None:
        """Why PX4 could not fly ``custom`` now (its mode requirements: the
        estimate the mode needs is not valid yet), in PX4's words; None when
        it can. The rig's modes need an attitude only (its position modes are
        refused by :meth:`position_mode_problem`)."""
        if self.airframe != "quadrotor":
            return None
        needs = REQUIREMENTS.get(custom, ())
        if custom == MISSION and not pf.mission_available:
            needs = ()  # the paper's reference flight: attitudes only
        elif custom == OFFBOARD:
            # PX4's offboard check: position setpoints need the position, velocity ones the velocity
            needs = ("local_position",) * pf.offboard_position + ("local_velocity",) * pf.offboard_velocity
        for need, flag, text in REQUIREMENT_CHECKS:
            if need in needs and not getattr(pf, flag):
                return text
        return None

    def _rate_problem(self, sim_hz: float | None) -> str | None:
        """PPC_RATE_HZ against the SITL's step: the law steps at most once per
        state, so it runs at the rate it is set to only when that is the
        SITL's rate divided by a whole number."""
        if sim_hz is None:
            return None
        rate = self.params["PPC_RATE_HZ"]
        if rate > sim_hz * (1.0 + 1e-6):
            return f"PPC_RATE_HZ {rate:g} > SITL rate {sim_hz:.6g} Hz"
        if abs(sim_hz / round(sim_hz / rate) - rate) > 1e-3 * rate:
            return f"PPC_RATE_HZ {rate:g} is not {sim_hz:.6g} Hz / n"
        return None

    # ------------------------------------------------------------------ arming and modes
    def arm(self, arm: bool, force: bool = False, pf: PreflightState | None = None) -> tuple[bool, str, list]:
        """(done, text to say, events). Arming needs ``pf``; an
        :class:`ArmingChange` to armed may still be undone by the facade
        (:meth:`cancel_arming`) when the law cannot start."""
        if not arm:
            if not self.armed:
                return True, "", []
            self.armed = False
            return True, "Disarmed", [ArmingChange(False)]
        if self.armed:
            return True, "", []
        why = self.arm_blocker(pf) if force else self.prearm_failure(pf)
        if why:
            return False, f"PreArm: {why}"[:50], []
        self.armed = True
        self.taken_off = False
        return True, "Armed" + (" (forced)" if force else ""), [ArmingChange(True)]

    def cancel_arming(self) -> None:
        self.armed = False

    # ------------------------------------------------------------------ landed: auto-disarm
    def check_landed(self, t: float, landed: bool):
        """COM_DISARM_LAND (PX4): disarm once the land detector has said
        landed for that long (s), after a takeoff since the arming (PX4's
        commander: before one, only COM_DISARM_PRFLT would disarm, not
        modelled); a negative value never disarms. Called only while the
        position loop flies (docs/vehicle-modules.md says why)."""
        if not self.armed or not landed:
            self.taken_off = self.taken_off or self.armed
            self.landed_since = None
            return NOTHING
        if not self.taken_off:
            return NOTHING
        if self.landed_since is None:
            self.landed_since = t
        delay = self.params["COM_DISARM_LAND"]
        if delay < 0.0 or not timed_out(t, self.landed_since, delay):
            return NOTHING
        self.landed_since = None
        self.counters["auto_disarm:landed"] += 1
        return [MavlinkLog(M.MAV_SEVERITY_INFO, "Landing detected, disarming")] + self.arm(False)[2]

    def set_mode(self, base_mode: int, custom: int, pf: PreflightState) -> tuple[str, str, list]:
        """A mode asked for by a ground station: (MAV_RESULT name, why refused, events)."""
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "DENIED", "mode change needs the custom-mode flag", []
        if custom not in modes.MODES.values():
            return "DENIED", f"mode {modes.name(custom)} is not supported", []
        if custom == self.mode:
            return "ACCEPTED", "", []
        blocked = self.arm_blocker(pf)
        if blocked in NO_STATE and custom != HOLD:
            return "DENIED", f"{modes.name(custom)} refused: {blocked}"[:50], []
        if custom == OFFBOARD and not self.setpoint_stream_running(pf.timestamp_s):
            return "DENIED", "OFFBOARD needs a running setpoint stream", []
        why = self.position_mode_problem(custom, pf)
        if why is not None:
            return "DENIED", why, []
        # PX4 (UserModeIntention::change): always allowed while disarmed -- arming then fails
        # in that mode; armed, a mode that cannot run is refused with the reason
        if self.armed:
            why = self.mode_cannot_run(custom, pf)
            if why is not None:
                return "TEMPORARILY_REJECTED", reject_text(custom), [MavlinkLog(M.MAV_SEVERITY_CRITICAL, why)]
        return "ACCEPTED", "", self.enter_mode(custom)

    def position_mode_problem(self, custom: int, pf: PreflightState) -> str | None:
        """Why a mode that flies positions cannot be entered: the rig has no
        position at all; the quadrotor none until the SITL has sent one."""
        if custom not in modes.POSITION_ONLY:
            return None
        if self.airframe != "quadrotor":
            return f"{modes.name(custom)} refused: the rig flies attitude only"[:50]
        if not pf.sitl_has_position:
            return f"{modes.name(custom)} refused: no local position"[:50]
        return None

    def enter_mode(self, custom: int) -> list:
        previous = self.mode
        self.mode = custom
        text = f"Mode {modes.name(previous)} -> {modes.name(custom)}"[:50]
        return [ModeChange(previous, custom), MavlinkLog(M.MAV_SEVERITY_INFO, text)]

    # ------------------------------------------------------------------ the offboard stream
    def setpoint_received(self, t: float) -> None:
        """An offboard setpoint was accepted at ``t``; a gap longer than the
        minimum rate allows starts a new stream."""
        if not self.setpoint_times or t - self.setpoint_times[-1] > self.setpoint_period_s:
            self.stream_start = t
        self.setpoint_times.append(t)

    def setpoint_stream_running(self, t: float | None) -> bool:
        """A stream counts as running when its last setpoint is younger than
        one period of the minimum rate (2 Hz: 0.5 s), the recent ones came at
        least that often, and it has run without such a gap for
        ``offboard_stream_s``. With the default 0 this is PX4's code (one
        setpoint younger than COM_OF_LOSS_T enables OFFBOARD), under which
        MAVSDK's set-one-setpoint-then-``start()`` works; 1.0 is PX4's
        documented rule ("enables offboard control only after receiving the
        signal for more than a second")."""
        if t is None or not self.setpoint_times:
            return False
        period = self.setpoint_period_s
        if t - self.setpoint_times[-1] > period:
            return False
        need = self.offboard_stream_s
        if need > 0.0 and (self.stream_start is None or t - self.stream_start < need):
            return False
        recent = [s for s in self.setpoint_times if t - s <= 4 * period]
        if len(recent) >= 2 and (recent[-1] - recent[0]) / (len(recent) - 1) > period:
            return False
        return True

    def _stream_too_slow(self, t: float) -> bool:
        """A stream whose recent setpoints came slower than the minimum rate
        (2 Hz) counts as lost, even before COM_OF_LOSS_T runs out."""
        recent = [s for s in self.setpoint_times if t - s <= 2.0]
        if len(recent) < 3:
            return False
        return (recent[-1] - recent[0]) / (len(recent) - 1) > self.setpoint_period_s

    def check_offboard(self, t: float, last_setpoint_t: float | None):
        """In OFFBOARD: no setpoint, none for COM_OF_LOSS_T, or a stream too
        slow is the setpoint-loss failsafe: HOLD."""
        if self.mode != OFFBOARD:
            return NOTHING
        if (
            last_setpoint_t is not None
            and not timed_out(t, last_setpoint_t, self.params["COM_OF_LOSS_T"])
            and not self._stream_too_slow(t)
        ):
            return NOTHING
        return self.enter_mode(HOLD) + [MavlinkLog(M.MAV_SEVERITY_CRITICAL, "Failsafe: offboard setpoints lost, HOLD")]

    # ------------------------------------------------------------------ the ground station
    def ground_station_heartbeat(self, sysid: int, t: float) -> list:
        self.gcs_seen[sysid] = t
        if self.gcs_lost:
            self.gcs_lost = False
            return [MavlinkLog(M.MAV_SEVERITY_NOTICE, "Ground station regained")]
        return []

    def check_ground_station(self, t: float):
        """Ground-station loss (as ArduPilot's FS_GCS_TIMEOUT): armed, some
        ground station was heard before, and none for COM_DL_LOSS_T. Only
        heartbeats of MAV_TYPE_GCS count. With NAV_DLL_ACT = 1 the vehicle
        holds; by default (0, as PX4) it only says so. Recovery is announced
        and does not restore the old mode."""
        if not self.armed or not self.gcs_seen or self.gcs_lost:
            return NOTHING
        if not timed_out(t, max(self.gcs_seen.values()), self.params["COM_DL_LOSS_T"]):
            return NOTHING
        self.gcs_lost = True
        self.counters["failsafe:gcs_lost"] += 1
        if self.params["NAV_DLL_ACT"] == 0:
            return [MavlinkLog(M.MAV_SEVERITY_WARNING, "Connection to ground station lost")]
        events = [MavlinkLog(M.MAV_SEVERITY_CRITICAL, "Failsafe: ground station lost, HOLD")]
        if self.mode != HOLD:
            events += self.enter_mode(HOLD)
        return events

    # ------------------------------------------------------------------ the SITL link
    def sim_loss_action(self) -> list:
        """Armed with no usable state (none, frozen, garbage): the law flies
        blind, so SIM_LOSS_ACT decides. HOLD takes effect from the first
        good state back (level, the yaw then); disarm is flight termination,
        as PX4 and ArduPilot offer for a lost attitude estimate."""
        self.counters["failsafe:sim_lost"] += 1
        action = self.params["SIM_LOSS_ACT"]
        if action == 1:
            events = [MavlinkLog(M.MAV_SEVERITY_CRITICAL, "Failsafe: SITL link lost, HOLD")]
            if self.mode != HOLD:
                events += self.enter_mode(HOLD)
            return events
        if action == 2:
            return [MavlinkLog(M.MAV_SEVERITY_EMERGENCY, "Failsafe: SITL link lost, disarming")] + self.arm(False)[2]
        return []
