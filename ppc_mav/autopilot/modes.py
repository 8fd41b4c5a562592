"""PX4 flight modes as MAVLink sees them.

PX4 packs its mode into HEARTBEAT.custom_mode as the union ``px4_custom_mode``
(``src/modules/commander/px4_custom_mode.h``): bytes 0-1 reserved, byte 2 the
main mode, byte 3 the sub mode, i.e. ``custom_mode = main << 16 | sub << 24``.
MAVProxy, QGroundControl and MAVSDK all decode it that way for an autopilot
that says ``MAV_AUTOPILOT_PX4``.
"""

from __future__ import annotations

MANUAL, ALTCTL, POSCTL, AUTO, ACRO, OFFBOARD, STABILIZED = 1, 2, 3, 4, 5, 6, 7
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6


def custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def decode(custom: int) -> tuple[int, int]:
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


#: the modes this vehicle flies, by the name PX4 and the ground tools use
MODES = {
    "STABILIZED": custom_mode(STABILIZED),
    "OFFBOARD": custom_mode(OFFBOARD),
    "AUTO.LOITER": custom_mode(AUTO, AUTO_LOITER),
    "AUTO.MISSION": custom_mode(AUTO, AUTO_MISSION),
    "ALTCTL": custom_mode(ALTCTL),
    "POSCTL": custom_mode(POSCTL),
    "AUTO.TAKEOFF": custom_mode(AUTO, AUTO_TAKEOFF),
    "AUTO.RTL": custom_mode(AUTO, AUTO_RTL),
    "AUTO.LAND": custom_mode(AUTO, AUTO_LAND),
}
NAMES = {v: k for k, v in MODES.items()}
#: the names PX4's commander says a mode by (``mode_util::nav_state_names``)
SPOKEN = {
    MODES[k]: v
    for k, v in (
        ("STABILIZED", "Stabilized"),
        ("OFFBOARD", "Offboard"),
        ("AUTO.LOITER", "Hold"),
        ("AUTO.MISSION", "Mission"),
        ("ALTCTL", "Altitude"),
        ("POSCTL", "Position"),
        ("AUTO.TAKEOFF", "Takeoff"),
        ("AUTO.RTL", "Return"),
        ("AUTO.LAND", "Land"),
    )
}
#: the modes that fly the position controller: they need a local position (the quadrotor's)
#: and refuse on the rig. AUTO.LOITER and AUTO.MISSION hold or fly positions on the
#: quadrotor and keep their attitude-only meaning on the rig (docs/vehicle-modules.md).
POSITION_ONLY = frozenset(MODES[k] for k in ("ALTCTL", "POSCTL", "AUTO.TAKEOFF", "AUTO.RTL", "AUTO.LAND"))


def name(custom: int) -> str:
    return NAMES.get(custom, f"UNKNOWN({decode(custom)[0]}.{decode(custom)[1]})")
