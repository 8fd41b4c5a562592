"""The recorded closed-loop time series that the analysis ring consumes.

A `Timeseries` holds N samples of an m-axis system whose controller has n
subsystems (the order of the strict-feedback chain). It is deliberately
controller-agnostic: it can be filled from an offline simulation or from a
flight log, and nothing here imports the controller.

Arrays (all float64, SI units, radians):

=============  ==========  ====================================================
key            shape       meaning
=============  ==========  ====================================================
t              (N,)        time, s, strictly increasing
y, yd          (N, m)      output and reference, rad
chi_lower      (N, m)      lower prescribed error bound, rad
chi_upper      (N, m)      upper prescribed error bound, rad
u              (N, m)      applied input (after saturation)
v              (N, m)      commanded input (before saturation); optional,
                           taken equal to `u` when absent
u_bound        ()          saturation bound; NaN means "no saturation"
z              (N, n, m)   controller's transformed errors z1..zn; optional
delta_hat      (N, n, m)   observer estimate of the lumped disturbance of each
                           subsystem (NaN where not observed); optional
delta_true     (N, n, m)   ground-truth lumped disturbance; optional
w_norm         (N, n, m)   Frobenius norm of the NN weights (NaN where not
                           observed); optional
axis_names     (m,)        axis labels (strings), unique
=============  ==========  ====================================================

Optional arrays that are absent are stored as ``None``. Keys that are not in
the table are ignored, so producers may store extra arrays in the same file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

REQUIRED_KEYS: tuple[str, ...] = (
    "t",
    "y",
    "yd",
    "chi_lower",
    "chi_upper",
    "u",
    "u_bound",
    "axis_names",
)
#: Per-subsystem arrays (N, n, m); any of them may be absent.
SUBSYSTEM_KEYS: tuple[str, ...] = ("z", "delta_hat", "delta_true", "w_norm")
OPTIONAL_KEYS: tuple[str, ...] = ("v",) + SUBSYSTEM_KEYS
_AXIS_KEYS: tuple[str, ...] = ("y", "yd", "chi_lower", "chi_upper", "u", "v")


@dataclasses.dataclass(frozen=True, eq=False)
class Timeseries:
    """Validated, read-only closed-loop record. See the module docstring.

    Build it with `Timeseries.from_arrays` or `load_timeseries`; the plain
    constructor does no validation.
    """

    t: np.ndarray
    y: np.ndarray
    yd: np.ndarray
    chi_lower: np.ndarray
    chi_upper: np.ndarray
    v: np.ndarray
    u: np.ndarray
    u_bound: float
    axis_names: tuple[str, ...]
    z: np.ndarray | None = None
    delta_hat: np.ndarray | None = None
    delta_true: np.ndarray | None = None
    w_norm: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        """N, the number of samples."""
        return int(self.t.shape[0])

    @property
    def n_axes(self) -> int:
        """m, the number of output axes."""
        return len(self.axis_names)

    @property
    def n_subsystems(self) -> int | None:
        """n, the order, or None when no per-subsystem array is present."""
        for key in SUBSYSTEM_KEYS:
            arr = getattr(self, key)
            if arr is not None:
                return int(arr.shape[1])
        return None

    @property
    def e(self) -> np.ndarray:
        """Tracking error y - yd, rad, shape (N, m)."""
        return self.y - self.yd

    @property
    def saturated(self) -> bool:
        """True when the record declares a finite saturation bound."""
        return bool(np.isfinite(self.u_bound))

    @classmethod
    def from_arrays(cls, *, source: str = "<arrays>", **arrays: Any) -> Timeseries:
        """Validate `arrays` (keyed as in the module table) into a Timeseries.

        `source` names the origin (usually a file path) in error messages.
        Raises ValueError naming `source` and the offending key.
        """
        return _build(arrays, source)


def _fail(source: str, msg: str) -> ValueError:
    return ValueError(f"{source}: {msg}")


def _float_array(arrays: Mapping[str, Any], key: str, source: str) -> np.ndarray:
    try:
        arr = np.array(arrays[key], dtype=np.float64)  # copy: we freeze it below
    except (TypeError, ValueError) as exc:
        raise _fail(source, f"key '{key}' is not numeric ({exc})") from exc
    arr.setflags(write=False)
    return arr


def _check_shape(arr: np.ndarray, shape: tuple[int, ...], key: str, source: str) -> None:
    if arr.shape != shape:
        raise _fail(source, f"key '{key}' has shape {arr.shape}, expected {shape}")


def _check_finite(arr: np.ndarray, key: str, source: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise _fail(source, f"key '{key}' has a non-finite value at sample {bad}")


def _axis_names(raw: Any, source: str) -> tuple[str, ...]:
    names = np.asarray(raw)
    if names.ndim != 1 or names.size == 0:
        raise _fail(source, f"key 'axis_names' must be a non-empty 1-D array, got shape {names.shape}")
    if names.dtype.kind not in "US":
        raise _fail(source, f"key 'axis_names' must hold strings, got dtype {names.dtype}")
    out = tuple(str(s.decode() if isinstance(s, bytes) else s) for s in names.tolist())
    if len(set(out)) != len(out):
        raise _fail(source, f"key 'axis_names' has duplicates: {list(out)}")
    return out


def _build(arrays: Mapping[str, Any], source: str) -> Timeseries:
    for key in REQUIRED_KEYS:
        if key not in arrays:
            raise _fail(source, f"missing required key '{key}'")

    names = _axis_names(arrays["axis_names"], source)
    m = len(names)

    t = _float_array(arrays, "t", source)
    if t.ndim != 1:
        raise _fail(source, f"key 't' must be 1-D, got shape {t.shape}")
    n_samples = t.shape[0]
    # Two samples are the least that define a duration and a difference.
    if n_samples < 2:
        raise _fail(source, f"key 't' has {n_samples} samples, need at least 2")
    _check_finite(t, "t", source)
    steps = np.diff(t)
    if not np.all(steps > 0):
        bad = int(np.argmax(steps <= 0))
        raise _fail(
            source, f"key 't' is not strictly increasing at sample {bad + 1} (t={t[bad]!r} then {t[bad + 1]!r})"
        )

    fields: dict[str, Any] = {"t": t, "axis_names": names}
    for key in _AXIS_KEYS:
        if key == "v" and key not in arrays:
            continue
        arr = _float_array(arrays, key, source)
        _check_shape(arr, (n_samples, m), key, source)
        _check_finite(arr, key, source)
        fields[key] = arr
    if "v" not in fields:
        fields["v"] = fields["u"]

    if not np.all(fields["chi_upper"] > fields["chi_lower"]):
        bad = int(np.argwhere(fields["chi_upper"] <= fields["chi_lower"])[0][0])
        raise _fail(
            source, f"keys 'chi_lower'/'chi_upper': bounds not ordered (chi_upper <= chi_lower) at sample {bad}"
        )

    u_bound = _float_array(arrays, "u_bound", source)
    if u_bound.ndim != 0:
        raise _fail(source, f"key 'u_bound' must be a scalar, got shape {u_bound.shape}")
    u_bound_f = float(u_bound)
    if not (np.isnan(u_bound_f) or (np.isfinite(u_bound_f) and u_bound_f > 0)):
        raise _fail(source, f"key 'u_bound' must be NaN (no saturation) or finite and > 0, got {u_bound_f!r}")
    fields["u_bound"] = u_bound_f

    n_sub: int | None = None
    n_key = ""
    for key in SUBSYSTEM_KEYS:
        if key not in arrays:
            fields[key] = None
            continue
        arr = _float_array(arrays, key, source)
        if arr.ndim != 3 or arr.shape[0] != n_samples or arr.shape[2] != m or arr.shape[1] < 1:
            raise _fail(source, f"key '{key}' has shape {arr.shape}, expected ({n_samples}, n, {m})")
        if n_sub is None:
            n_sub, n_key = arr.shape[1], key
        elif arr.shape[1] != n_sub:
            raise _fail(source, f"key '{key}' has n={arr.shape[1]} subsystems but key '{n_key}' has n={n_sub}")
        # NaN means "not observed"; infinities are never meaningful.
        if np.any(np.isinf(arr)):
            raise _fail(source, f"key '{key}' contains infinities")
        fields[key] = arr

    return Timeseries(**fields)


def load_timeseries(path: str | PathLike[str]) -> Timeseries:
    """Read and validate a `timeseries.npz` file written by `save_timeseries`
    (or any producer using the same keys). Raises ValueError naming `path`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as exc:  # e.g. object arrays that would need pickle
        raise _fail(str(path), f"cannot read arrays ({exc})") from exc
    return _build(arrays, str(path))


def save_timeseries(path: str | PathLike[str], ts: Timeseries) -> None:
    """Write `ts` to `path` (exactly that name; no '.npz' is appended) with
    np.savez_compressed. Absent optional arrays are not written."""
    arrays: dict[str, np.ndarray] = {
        "t": ts.t,
        "y": ts.y,
        "yd": ts.yd,
        "chi_lower": ts.chi_lower,
        "chi_upper": ts.chi_upper,
        "v": ts.v,
        "u": ts.u,
        "u_bound": np.asarray(ts.u_bound, dtype=np.float64),
        "axis_names": np.asarray(ts.axis_names, dtype=str),
    }
    for key in SUBSYSTEM_KEYS:
        arr = getattr(ts, key)
        if arr is not None:
            arrays[key] = arr
    # A file handle stops numpy from appending '.npz' to a name without it.
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
