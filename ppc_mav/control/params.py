"""Parameters of the prescribed-performance controller, one frozen dataclass
per concern. Every field says its unit and where its default comes from;
``__post_init__`` rejects bad values with a message naming the field.

Vectors are tuples over the ``m`` output channels (roll, pitch, yaw for the
quadrotor); ``gains`` has one row per backstepping step ``1..n``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

MAX_CENTRES = 32  # RBF centres per NN input: the grid has len**2 neurons, 1024 at most (the paper's is 5 x 5)


def _vector(name: str, values, *, positive: bool = False, nonnegative: bool = False):
    if not values:
        raise ValueError(f"{name}: must not be empty")
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {v!r}")
        if positive and v <= 0.0:
            raise ValueError(f"{name}: must be > 0, got {v!r}")
        if nonnegative and v < 0.0:
            raise ValueError(f"{name}: must be >= 0, got {v!r}")


def _scalar(name: str, value, *, positive: bool = False):
    _vector(name, (value,), positive=positive)


def check_width(name: str, values, m: int):
    if len(values) != m:
        raise ValueError(f"{name}: needs {m} values (one per channel), got {len(values)}")


@dataclass(frozen=True)
class PerformanceParams:
    """The prescribed bounds (Sec. 2.3, eq. 25); per channel."""

    rho0: tuple[float, ...] = field(
        metadata={"doc": "rho_i0, initial bound half-width (output unit, rad). Paper Sec. 5: (8, 8, 10)."}
    )
    rho_inf: tuple[float, ...] = field(metadata={"doc": "rho_i_inf, final bound half-width (rad). Paper: 0.5."})
    decay_per_s: tuple[float, ...] = field(
        metadata={"doc": "l_i, decay rate of rho (1/s), rho = (rho0 - rho_inf) exp(-l t) + rho_inf. Paper: 0.9."}
    )
    sigma_lower: tuple[float, ...] = field(
        metadata={"doc": "sigma_i1, scale of the bound on the overshoot side (-). Paper: 1."}
    )
    sigma_upper: tuple[float, ...] = field(
        metadata={"doc": "sigma_i2, scale of the bound on the side of the initial error (-). Paper: 1."}
    )

    def __post_init__(self):
        m = len(self.rho0)
        for name in ("rho0", "rho_inf", "decay_per_s", "sigma_lower", "sigma_upper"):
            values = getattr(self, name)
            check_width(name, values, m)
            _vector(name, values, positive=True)
        for i, (a, b) in enumerate(zip(self.rho0, self.rho_inf)):
            if b > a:
                raise ValueError(f"rho_inf: channel {i} ({b}) exceeds rho0 ({a}); the funnel must shrink")

    @property
    def width(self) -> int:
        return len(self.rho0)


@dataclass(frozen=True)
class ObserverParams:
    """The finite-time NN disturbance observer (Sec. 3.1, eqs. 10-16)."""

    observed: tuple[bool, ...] = field(
        metadata={
            "doc": "Which subsystems 1..n get an observer. The quadrotor's Delta1 = 0 is known (eq. 74), so the paper configs observe only subsystem 2."
        }
    )
    nu: tuple[float, ...] = field(
        metadata={
            "doc": "nu_i, gain of the tanh term, >= the NN approximation error bound (rad/s^2 for subsystem 2). Paper: 1."
        }
    )
    k0: tuple[float, ...] = field(
        metadata={"doc": "k_0i diagonal, gain of the fractional-power term. Paper: diag(0.01, 0.01, 0.1)."}
    )
    learning_rate: tuple[float, ...] = field(
        metadata={"doc": "Gamma_j per channel (1/s per unit activation^2). Paper: (180, 80, 150)."}
    )
    sigma_mod: tuple[float, ...] = field(
        metadata={"doc": "kappa_j per channel, sigma-modification (-). Paper: (0.1, 0.1, 0.05)."}
    )
    power_num: int = field(default=9, metadata={"doc": "a_i of alpha = a/b, positive odd. Paper: 9."})
    power_den: int = field(default=11, metadata={"doc": "b_i of alpha = a/b, positive odd, > a. Paper: 11."})
    tanh_width: float = field(
        default=1.0 / (1.0 + 0.9**2),
        metadata={
            "doc": "theta of tanh(s/theta) (unit of s). Paper: 1/(1 + l^2) with l undefined; we read l as the funnel rate 0.9 (NOTES point 5)."
        },
    )
    centres: tuple[float, ...] = field(
        default=(-2.0, -1.0, 0.0, 1.0, 2.0),
        metadata={
            "doc": "RBF centre values on each of the 2 NN inputs (x_ij, dx_hat_ij/dt); the grid has len**2 neurons. Not given by the paper: a 5 x 5 grid on [-2, 2]."
        },
    )
    centre_width: float = field(
        default=2.0, metadata={"doc": "b_j, width of every Gaussian (eq. 11). Not given by the paper: 2."}
    )

    def __post_init__(self):
        m = len(self.nu)
        for name in ("nu", "k0", "learning_rate", "sigma_mod"):
            check_width(name, getattr(self, name), m)
            _vector(name, getattr(self, name), positive=True)
        for name in ("power_num", "power_den"):
            v = getattr(self, name)
            if v <= 0 or v % 2 == 0:
                raise ValueError(f"{name}: must be a positive odd integer, got {v!r}")
        if self.power_num >= self.power_den:
            raise ValueError(f"power_num: must be < power_den ({self.power_den}), got {self.power_num}")
        _scalar("tanh_width", self.tanh_width, positive=True)
        _scalar("centre_width", self.centre_width, positive=True)
        _vector("centres", self.centres)
        if len(self.centres) > MAX_CENTRES:
            raise ValueError(
                f"centres: at most {MAX_CENTRES} values ({MAX_CENTRES}**2 neurons per channel), got {len(self.centres)}"
            )

    @property
    def alpha(self) -> float:
        return self.power_num / self.power_den


@dataclass(frozen=True)
class SaturationParams:
    """Input saturation and its auxiliary system (Sec. 4, eqs. 56-64)."""

    enabled: bool = field(
        default=False, metadata={"doc": "Apply sat(v) and the gamma system. Paper: Case 1 off, Case 2 on."}
    )
    bound: float = field(
        default=math.inf, metadata={"doc": "u_b, per-channel bound on the input (unit of u). Paper Case 2: 0.3."}
    )
    gamma_in_error: bool = field(
        default=True,
        metadata={
            "doc": "Measure z_n against alpha_{n-1} + gamma, as (60)-(63) need. False gives the other reading, kept to measure its effect."
        },
    )

    def __post_init__(self):
        if self.enabled:
            _scalar("bound", self.bound, positive=True)


@dataclass(frozen=True)
class PPCParams:
    """The whole prescribed-performance controller."""

    gains: tuple[tuple[float, ...], ...] = field(
        metadata={"doc": "k_1..k_n diagonals, one row per step. Paper: k1 = (60, 42.5, 64), k2 = (600, 595, 420)."}
    )
    performance: PerformanceParams
    observer: ObserverParams
    saturation: SaturationParams = field(default_factory=SaturationParams)
    law: Literal["projection", "inverse"] = field(
        default="projection",
        metadata={"doc": "Final law: the paper's phi-projection (48) or u = b^-1 w (NOTES point 9)."},
    )
    projection_threshold: float = field(
        default=1e-6, metadata={"doc": "Below this |z_n| the projection law uses b^-1 w (unit of x_n)."}
    )
    max_dt_s: float = field(
        default=0.02, metadata={"doc": "Clamp of the time step between two control updates (s), as PX4 clamps dt."}
    )

    def __post_init__(self):
        m = self.performance.width
        if len(self.gains) < 2:
            raise ValueError(f"gains: needs one row per step, n >= 2 rows, got {len(self.gains)}")
        for i, row in enumerate(self.gains, start=1):
            check_width(f"gains[k{i}]", row, m)
            _vector(f"gains[k{i}]", row, positive=True)
        check_width("observer.nu", self.observer.nu, m)
        if len(self.observer.observed) != self.order:
            raise ValueError(
                f"observer.observed: needs {self.order} flags (one per subsystem), got {len(self.observer.observed)}"
            )
        if self.law not in ("projection", "inverse"):
            raise ValueError(f"law: must be 'projection' or 'inverse', got {self.law!r}")
        _scalar("projection_threshold", self.projection_threshold, positive=True)
        _scalar("max_dt_s", self.max_dt_s, positive=True)

    @property
    def order(self) -> int:
        return len(self.gains)

    @property
    def width(self) -> int:
        return self.performance.width
