"""A flight log (.tlog) turned into the time series the analysis reads.

Everything comes from the log alone: the controller's internals
(``DEBUG_FLOAT_ARRAY`` ``PPC``, layout in :mod:`ppc_mav.mavlink.wire`)
give the attitude, reference, bounds, transformed errors, observer estimate,
NN weight norms and inputs at the telemetry rate; the SITL's ground truth
(``DEBUG_FLOAT_ARRAY`` ``TRUTH``, from component 200) gives the true lumped
disturbance, interpolated onto the internals' times; the parameters
(``PARAM_VALUE`` ``PPC_SAT_EN``/``PPC_SAT_UB``) give the saturation bound.
Times are the simulation clock (``time_usec``), not the log's wall stamps.

Only samples where the PPC law was flying (finite bounds) are kept. A log
cut short is read up to its last whole record; a file that is not a tlog, or
a log with no PPC flight in it, raises :class:`LogError` saying so.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from ..gcs.tlog import scan
from ..mavlink.wire import INT32, INTERNALS, TRUTH, TRUTH_COMPONENT, decode_value
from .timeseries import Timeseries

_PLAUSIBLE_US = (9.0e14, 4.0e15)  # 1998 .. 2096 as UNIX microseconds


class LogError(ValueError):
    """The log cannot be analysed; the message says why and where."""


@dataclass(frozen=True)
class LogSummary:
    """What was found in the log besides the time series."""

    path: str
    messages: int
    ppc_samples: int
    truth_samples: int
    first_armed_s: float | None
    last_s: float | None
    torn_tail: bool
    params: dict


def _check_is_tlog(path: Path) -> bool:
    """True when the file starts like a tlog; also tells whether its tail is torn."""
    data = path.read_bytes()
    if len(data) == 0:
        raise LogError(f"{path}: the file is empty")
    if len(data) < 9:
        raise LogError(f"{path}: too short to be a tlog ({len(data)} bytes)")
    stamp = struct.unpack(">Q", data[:8])[0]
    if not (_PLAUSIBLE_US[0] <= stamp <= _PLAUSIBLE_US[1]) or data[8] not in (0xFD, 0xFE):
        raise LogError(
            f"{path}: not a tlog (a tlog record is an 8-byte big-endian microsecond time stamp "
            "followed by a MAVLink frame; this file starts otherwise)"
        )
    _, good_length = scan(data)  # the records that are whole
    return good_length != len(data)


def read_log(path: str | Path) -> tuple[Timeseries, LogSummary]:
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file")
    torn = _check_is_tlog(path)
    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    ppc_rows, ppc_t, truth_rows, truth_t = [], [], [], []
    params: dict[str, float] = {}
    count = 0
    while True:
        try:
            m = conn.recv_match()
        except Exception as exc:  # a garbled record in the middle: stop there, say so
            raise LogError(f"{path}: unreadable record after {count} messages: {exc}") from None
        if m is None:
            break
        count += 1
        kind = m.get_type()
        if kind == "DEBUG_FLOAT_ARRAY":
            if m.name == "PPC" and m.get_srcComponent() != TRUTH_COMPONENT:
                ppc_t.append(m.time_usec * 1e-6)
                ppc_rows.append(list(m.data))
            elif m.name == "TRUTH":
                truth_t.append(m.time_usec * 1e-6)
                truth_rows.append(list(m.data))
        elif kind == "PARAM_VALUE":
            params[m.param_id] = m.param_value
    conn.close()
    if count == 0:
        raise LogError(f"{path}: no MAVLink messages in the log")
    if not ppc_rows:
        raise LogError(
            f"{path}: no controller internals (DEBUG_FLOAT_ARRAY 'PPC') in {count} messages: "
            "was the log recorded on the vehicle's ground link?"
        )
    t = np.array(ppc_t)
    rows = np.array(ppc_rows, dtype=float)
    flying = np.all(np.isfinite(rows[:, slice(*INTERNALS["chi_lower"])]), axis=1)
    if not flying.any():
        raise LogError(
            f"{path}: the PPC law never flew in this log ({len(rows)} internals samples, none armed "
            "with the PPC law active): no setpoints or no arming, nothing to judge against the funnel"
        )
    t, rows = t[flying], rows[flying]
    t, keep = np.unique(t, return_index=True)  # a repeated sample (retransmission) counts once
    rows = rows[keep]
    col = lambda key: rows[:, slice(*INTERNALS[key])]
    n = len(t)
    nan3 = np.full((n, 3), np.nan)
    delta_true = np.full((n, 2, 3), np.nan)
    if truth_rows:
        tt = np.array(truth_t)
        tr = np.array(truth_rows, dtype=float)
        tt, k = np.unique(tt, return_index=True)
        tr = tr[k]
        delta_true[:, 0] = 0.0
        first = TRUTH["delta2"][0]
        for j in range(3):
            delta_true[:, 1, j] = np.interp(t, tt, tr[:, first + j], left=np.nan, right=np.nan)
    sat_en = params.get("PPC_SAT_EN")
    sat_en = decode_value(sat_en, INT32) if sat_en is not None else 0
    u_bound = float(params["PPC_SAT_UB"]) if (sat_en and "PPC_SAT_UB" in params) else math.nan
    ts = Timeseries.from_arrays(
        source=str(path),
        t=t,
        y=col("y"),
        yd=col("yd"),
        chi_lower=col("chi_lower"),
        chi_upper=col("chi_upper"),
        v=col("v"),
        u=col("u"),
        u_bound=np.float64(u_bound),
        z=np.stack([col("z1"), col("z2")], axis=1),
        delta_hat=np.stack([nan3, col("delta_hat")], axis=1),
        w_norm=np.stack([nan3, col("w_norm")], axis=1),
        delta_true=delta_true,
        axis_names=np.array(["roll", "pitch", "yaw"]),
    )
    summary = LogSummary(
        path=str(path),
        messages=count,
        ppc_samples=n,
        truth_samples=len(truth_rows),
        first_armed_s=float(t[0]),
        last_s=float(t[-1]),
        torn_tail=torn,
        params=params,
    )
    return ts, summary
