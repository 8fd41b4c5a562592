"""The vehicle's onboard log, as the facade meets it: PX4's ``logger`` and ``mavlink_log_handler`` together.

:class:`FlightLog` owns the :class:`~.logger.OnboardLogger` (the ULog file
of every control step, :mod:`.logger`) and the :class:`~.logtransfer.LogServer`
(the MAVLink log protocol over the same folder, :mod:`.logtransfer`). The
facade calls one hook per event -- boot, arming, mode, control step,
STATUSTEXT, parameter change, log request -- with plain values, and pulls the
log protocol's answers with :meth:`FlightLog.pump`.

Pacing: LOG_DATA is sent at most :data:`LOG_DATA_PER_S` messages per wall
second (a token bucket :data:`LOG_DATA_BURST` deep), so a download costs the
control loop a bounded share whatever the ground asks for. PX4 bounds each
``send()`` of its log handler by the link's free transmit buffer (and 256 KiB);
a UDP socket here is never full, so the bound is a rate instead:
4000 x 90 B = 360 kB/s, a 3.5 MB log of a 7 s flight at 1 kHz in about 10 s.

SDLOG_MODE is read when a file would start (arming, or boot for modes 1 and
2): a change takes effect from the next arming. PX4 marks it reboot-required;
this vehicle has no reboot, and the next arming is the nearest point where a
file starts.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from .logger import BOOT_TO_DISARM, BOOT_TO_SHUTDOWN, LoggerConfig, OnboardLogger
from .logtransfer import LogServer
from .topics import MavlinkLog

LOG_DATA_PER_S = 4000.0  #: LOG_DATA (and LOG_ENTRY) messages per wall second, at most
LOG_DATA_BURST = 64  #: ... and at most this many at once (the bucket's depth)


class FlightLog:
    """``root`` the log folder, ``mode`` SDLOG_MODE at boot, ``params`` and ``defaults`` the
    parameter table's values and defaults (name -> int or float), ``info``/``texts`` extra
    'I' and 'M' messages for each file (the scenario's name and TOML); ``position``: the vehicle
    has a position side (GNSS, baro, estimate, battery, land detector), logged as PX4's topics."""

    def __init__(
        self,
        root,
        mode: int,
        order: int,
        width: int,
        params: dict,
        defaults: dict,
        system_id: int,
        info: dict | None = None,
        texts: dict | None = None,
        position: bool = False,
    ):
        self.logger = OnboardLogger(
            LoggerConfig(root=Path(root), mode=int(mode)),
            order,
            width,
            params,
            defaults=defaults,
            info=info,
            system_id=system_id,
            texts=texts,
            position=position,
        )
        #: one step of the law, ``control_step(t, x, yd, u, diag, body_rates, outputs, thrust)``:
        #: ``x`` (2, 3) what it read, ``yd`` (3,) the reference, ``u`` the torque (N m), ``diag``
        #: the PPC law's diagnostics (None while the baseline flies), ``outputs`` the mixer's,
        #: ``thrust`` the collective thrust (fraction; NED: along -z). The logger's own method,
        #: bound here: the step, every control step, costs no forwarding call
        self.control_step = self.logger.vehicle_step
        self.server = LogServer(root, writing=self.writing)
        self._mode = int(mode)
        self._link = "gcs"  # the link of the last log request: its answers go there
        self._tokens = float(LOG_DATA_BURST)
        self._last_wall: float | None = None

    def writing(self) -> Path | None:
        """The file being written, None between files."""
        return self.logger.files[-1] if self.logger.logging else None

    @property
    def logging(self) -> bool:
        return self.logger.file is not None

    @property
    def busy(self) -> bool:
        """A log request is being answered (the process should come back soon)."""
        return self.server.busy

    # ------------------------------------------------------------------ the vehicle's events
    def _failed(self) -> MavlinkLog | None:
        """A log that was due and could not be opened, to be said (PX4's logger says it critical)."""
        error, self.logger.open_error = self.logger.open_error, None
        return None if error is None else MavlinkLog(mavlink.MAV_SEVERITY_CRITICAL, error, "log_open_failed")

    def boot(self, t: float, custom_mode: int) -> MavlinkLog | None:
        self.logger.vehicle_status(t, custom_mode)
        self.logger.boot(t)
        return self._failed()

    def arming(self, t: float, armed: bool) -> MavlinkLog | None:
        if armed and not self.logging and self._mode != self.logger.config.mode:
            self.logger.config = dataclasses.replace(self.logger.config, mode=self._mode)
            if self._mode in (BOOT_TO_DISARM, BOOT_TO_SHUTDOWN):
                # the boot these modes start from is past: the file starts here, as if booted now
                self.logger.has_disarmed = False
                self.logger.boot(t)
        self.logger.arming(t, armed)
        return self._failed()

    def mode(self, t: float, custom_mode: int) -> None:
        self.logger.vehicle_status(t, custom_mode)

    def parameter(self, t: float, name: str, value) -> None:
        if name == "SDLOG_MODE":
            self._mode = int(value)
        self.logger.parameter(t, name, value)

    def statustext(self, t: float, severity: int, text: str) -> None:
        self.logger.statustext(t, severity, text)

    # ------------------------------------------------------------------ the log protocol
    def request(self, link: str, msg) -> None:
        """LOG_REQUEST_LIST, LOG_REQUEST_DATA, LOG_REQUEST_END or LOG_ERASE from ``link``."""
        self._link = link
        self.server.handle(msg)

    def pump(self, now_wall: float) -> list[tuple[str, object]]:
        """The answers due now, ``(link, message)``, at most :data:`LOG_DATA_PER_S` per wall second."""
        last, self._last_wall = self._last_wall, now_wall
        if last is not None:
            self._tokens = min(float(LOG_DATA_BURST), self._tokens + max(now_wall - last, 0.0) * LOG_DATA_PER_S)
        if not self.server.busy:
            return []
        n = int(self._tokens)
        if n < 1:
            return []
        self.server.burst = n
        out = self.server.poll()
        self._tokens -= len(out)
        return [(self._link, m) for m in out]

    def close(self) -> None:
        """Close the file being written (a clean end: the last samples and a sync message)."""
        self.logger.shutdown()
        self.server._stop()  # the file it serves from, if any
