"""An onboard ULog (``.ulg``, :mod:`ppc_mav.autopilot.logger`) turned into the time series the analysis reads.

Unlike the ground link's ``.tlog`` (internals at the telemetry rate), the
onboard log has every control step: ``ppc_internals`` carries the exact
doubles the law saw and returned, so the metrics of a lockstep flight are the
offline loop's to rounding. Times are ``t_s``, the time the law was given;
the saturation bound comes from the parameters ``PPC_SAT_EN`` / ``PPC_SAT_UB``
(their last values in the log). Only the steps where the PPC law flew
(``active`` = 1) are kept. A file cut short (a killed vehicle) is read up to
its last whole message, as pyulog reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .timeseries import Timeseries


class UlogReadError(ValueError):
    """The file cannot be analysed; the message says why and where."""


@dataclass(frozen=True)
class UlogSummary:
    path: str
    samples: int
    first_active_s: float
    last_s: float
    params: dict
    dropouts: int
    corrupt: bool
    axis_names: tuple[str, ...]


def _columns(data: dict, name: str) -> np.ndarray:
    """(N, m) from pyulog's flattened ``name[0]``, ``name[1]`` ... columns."""
    cols = []
    while f"{name}[{len(cols)}]" in data:
        cols.append(data[f"{name}[{len(cols)}]"])
    if not cols:
        raise KeyError(name)
    return np.stack(cols, axis=1).astype(np.float64)


def read_ulog(path: str | Path) -> tuple[Timeseries, UlogSummary]:
    from pyulog import ULog
    from pyulog.core import ULogException

    path = Path(path)
    if not path.exists():
        raise UlogReadError(f"{path}: no such file")
    try:
        log = ULog(str(path), ["ppc_internals"])
    except ULogException as exc:
        raise UlogReadError(f"{path}: not a ULog ({exc})") from None
    except (IndexError, ValueError, KeyError) as exc:
        raise UlogReadError(f"{path}: unreadable ULog ({type(exc).__name__}: {exc})") from None
    try:
        data = log.get_dataset("ppc_internals").data
    except (KeyError, IndexError, ValueError):
        raise UlogReadError(
            f"{path}: no ppc_internals samples: the PPC law never ran while this log was written "
            f"(topics: {', '.join(sorted({d.name for d in log.data_list})) or 'none'})"
        ) from None
    active = data["active"] == 1
    if not active.any():
        raise UlogReadError(
            f"{path}: {len(active)} ppc_internals samples but none with the PPC law flying "
            "(the baseline flew throughout)"
        )
    d = {k: v[active] for k, v in data.items()}
    params = dict(log.initial_parameters)
    for _, name, value in log.changed_parameters:
        params[name] = value
    order = int(log.msg_info_dict.get("ppc_order", 2))
    m = _columns(d, "y").shape[1]
    names = ("roll", "pitch", "yaw") if m == 3 else tuple(f"ch{i + 1}" for i in range(m))
    stack = lambda prefix: np.stack([_columns(d, f"{prefix}{k}") for k in range(1, order + 1)], axis=1)
    sat_on = int(params.get("PPC_SAT_EN", 0)) == 1
    u_bound = float(params["PPC_SAT_UB"]) if sat_on and "PPC_SAT_UB" in params else math.nan
    t = d["t_s"].astype(np.float64)
    ts = Timeseries.from_arrays(
        source=str(path),
        t=t,
        y=_columns(d, "y"),
        yd=_columns(d, "yd"),
        chi_lower=_columns(d, "chi_lower"),
        chi_upper=_columns(d, "chi_upper"),
        v=_columns(d, "v"),
        u=_columns(d, "u"),
        u_bound=np.float64(u_bound),
        z=stack("z"),
        delta_hat=stack("delta_hat"),
        w_norm=stack("w_norm"),
        axis_names=np.array(names),
    )
    summary = UlogSummary(
        path=str(path),
        samples=len(t),
        first_active_s=float(t[0]),
        last_s=float(t[-1]),
        params=params,
        dropouts=len(log.dropouts),
        corrupt=bool(log.file_corruption),
        axis_names=names,
    )
    return ts, summary


def export_table(path: str | Path, out: Path, fmt: str) -> list[Path]:
    """Every topic of the log as a table (one row per sample, pyulog's column
    names, ``timestamp`` in us), ``<out>/<topic>.csv`` or ``.parquet``."""
    from pyulog import ULog

    log = ULog(str(path))
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for ds in log.data_list:
        name = ds.name if ds.multi_id == 0 else f"{ds.name}_{ds.multi_id}"
        cols = list(ds.data.keys())
        if fmt == "parquet":
            try:
                import pyarrow as pa
                import pyarrow.parquet as pq
            except ImportError:
                raise UlogReadError("--parquet needs pyarrow (pip install pyarrow); --csv needs nothing") from None
            target = out / f"{name}.parquet"
            pq.write_table(pa.table({c: ds.data[c] for c in cols}), target)
        else:
            target = out / f"{name}.csv"
            table = np.column_stack([ds.data[c].astype(np.float64) for c in cols])
            np.savetxt(target, table, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
        written.append(target)
    return written
