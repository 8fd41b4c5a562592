"""Every controller gain, bound, observer and saturation setting as a MAVLink
parameter, and back.

Names: ``PPC_<what>_<axis>`` with axis R, P, Y (roll, pitch, yaw), at most 16
characters. Two kinds of rule. A value that is wrong by itself (outside its
range, an even power, a zero gain) is refused when it is set
(:func:`check_value` and the ranges of the specs). A rule between parameters
(rho_inf <= rho0 per axis, a < b) is checked on the whole table
(:func:`inconsistency`), so a parameter file loads in any order; the vehicle
refuses to arm while it is broken. :func:`ppc_from_values` builds the frozen
controller parameters from the whole table at once.
"""

from __future__ import annotations

import dataclasses

from ..control.baseline import BaselineParams
from ..control.params import PPCParams
from .params import INT32, REAL32, ParamSpec

AXES = "RPY"
BIG = 1e7


def _per_axis(prefix, values, lo, hi, doc, unit=""):
    return [
        ParamSpec(f"{prefix}_{a}", REAL32, float(v), lo, hi, f"{doc} ({'roll pitch yaw'.split()[i]})", unit)
        for i, (a, v) in enumerate(zip(AXES, values))
    ]


def ppc_specs(p: PPCParams) -> list[ParamSpec]:
    """Parameter specs with ``p``'s values as defaults (order 2, width 3)."""
    if p.order != 2 or p.width != 3:
        raise ValueError("the autopilot's parameter map is for the attitude case: order 2, width 3")
    f, o, s = p.performance, p.observer, p.saturation
    specs = []
    specs += _per_axis("PPC_K1", p.gains[0], 1e-6, BIG, "backstepping gain k1, eq. (33)", "1/s")
    specs += _per_axis("PPC_K2", p.gains[1], 1e-6, BIG, "backstepping gain k2, eq. (48)", "1/s")
    specs += _per_axis("PPC_RHO0", f.rho0, 1e-6, 100.0, "initial funnel half-width rho0", "rad")
    specs += _per_axis("PPC_RHOINF", f.rho_inf, 1e-6, 100.0, "final funnel half-width rho_inf", "rad")
    specs += _per_axis("PPC_DECAY", f.decay_per_s, 1e-6, 1000.0, "funnel decay rate l", "1/s")
    specs += _per_axis("PPC_SIGLO", f.sigma_lower, 1e-6, 100.0, "funnel scale sigma_1 (overshoot side)")
    specs += _per_axis("PPC_SIGHI", f.sigma_upper, 1e-6, 100.0, "funnel scale sigma_2")
    specs += _per_axis("PPC_OBS_NU", o.nu, 1e-9, BIG, "observer tanh gain nu, eq. (14)")
    specs += _per_axis("PPC_OBS_K0", o.k0, 1e-9, BIG, "observer power gain k0, eq. (14)")
    specs += _per_axis("PPC_OBS_GAM", o.learning_rate, 1e-9, BIG, "NN learning rate Gamma, eq. (16)")
    specs += _per_axis("PPC_OBS_KAP", o.sigma_mod, 1e-9, BIG, "NN sigma-modification kappa, eq. (16)")
    specs += [
        ParamSpec("PPC_OBS_THETA", REAL32, o.tanh_width, 1e-9, BIG, "observer tanh width theta, eq. (14)"),
        ParamSpec("PPC_OBS_A", INT32, o.power_num, 1, 99, "fractional power numerator a (odd, < b)"),
        ParamSpec("PPC_OBS_B", INT32, o.power_den, 1, 99, "fractional power denominator b (odd)"),
        ParamSpec("PPC_SAT_EN", INT32, int(s.enabled), 0, 1, "input saturation and gamma system, Sec. 4"),
        ParamSpec("PPC_SAT_UB", REAL32, s.bound if s.enabled else 1.0, 1e-9, BIG, "saturation bound u_b, eq. (56)"),
        ParamSpec(
            "PPC_LAW", INT32, 0 if p.law == "projection" else 1, 0, 1, "final law: 0 projection (48), 1 u = b^-1 w"
        ),
    ]
    return specs


def check_value(name: str, value) -> None:
    """ValueError for a value that is invalid whatever the other parameters say."""
    if name in ("PPC_OBS_A", "PPC_OBS_B") and int(value) % 2 == 0:
        raise ValueError(f"{int(value)} is even; the fractional power a/b needs odd a and b, eq. (14)")


def inconsistency(values) -> str | None:
    """The first broken rule between parameters of ``values`` (the table:
    name -> value), in parameter names, or None."""
    for a in AXES:
        lo, hi = values[f"PPC_RHOINF_{a}"], values[f"PPC_RHO0_{a}"]
        if lo > hi:
            return f"PPC_RHOINF_{a} {lo:g} > PPC_RHO0_{a} {hi:g}"
    num, den = values["PPC_OBS_A"], values["PPC_OBS_B"]
    if num >= den:
        return f"PPC_OBS_A {num} >= PPC_OBS_B {den}"
    return None


def ppc_from_values(p: PPCParams, values) -> PPCParams:
    """``p`` with every ``PPC_*`` value of ``values`` (the table) applied at
    once and validated once: the result does not depend on the order the
    values were set in. With saturation off the bound stays ``p``'s."""

    def axes(prefix):
        return tuple(float(values[f"{prefix}_{a}"]) for a in AXES)

    f, o, s = p.performance, p.observer, p.saturation
    sat_on = bool(values["PPC_SAT_EN"])
    return dataclasses.replace(
        p,
        gains=(axes("PPC_K1"), axes("PPC_K2")),
        performance=dataclasses.replace(
            f,
            rho0=axes("PPC_RHO0"),
            rho_inf=axes("PPC_RHOINF"),
            decay_per_s=axes("PPC_DECAY"),
            sigma_lower=axes("PPC_SIGLO"),
            sigma_upper=axes("PPC_SIGHI"),
        ),
        observer=dataclasses.replace(
            o,
            nu=axes("PPC_OBS_NU"),
            k0=axes("PPC_OBS_K0"),
            learning_rate=axes("PPC_OBS_GAM"),
            sigma_mod=axes("PPC_OBS_KAP"),
            tanh_width=float(values["PPC_OBS_THETA"]),
            power_num=int(values["PPC_OBS_A"]),
            power_den=int(values["PPC_OBS_B"]),
        ),
        saturation=dataclasses.replace(s, enabled=sat_on, bound=float(values["PPC_SAT_UB"]) if sat_on else s.bound),
        law="projection" if int(values["PPC_LAW"]) == 0 else "inverse",
    )


def baseline_from_values(b: BaselineParams, values) -> BaselineParams:
    """``b`` with every ``BL_*`` value of ``values`` applied at once."""

    def axes(prefix):
        return tuple(float(values[f"{prefix}_{a}"]) for a in AXES)

    return dataclasses.replace(
        b,
        angle_p=axes("BL_ANG_P"),
        rate_p=axes("BL_RATE_P"),
        rate_i=axes("BL_RATE_I"),
        rate_d=axes("BL_RATE_D"),
        rate_limit_rad_s=axes("BL_RATE_MAX"),
    )


def baseline_specs(b: BaselineParams) -> list[ParamSpec]:
    specs = []
    specs += _per_axis("BL_ANG_P", b.angle_p, 1e-6, 1e4, "baseline angle P", "1/s")
    specs += _per_axis("BL_RATE_P", b.rate_p, 1e-6, 1e5, "baseline rate P", "1/s")
    specs += _per_axis("BL_RATE_I", b.rate_i, 0.0, 1e5, "baseline rate I", "1/s^2")
    specs += _per_axis("BL_RATE_D", b.rate_d, 0.0, 1e3, "baseline rate D")
    specs += _per_axis("BL_RATE_MAX", b.rate_limit_rad_s, 1e-6, 100.0, "baseline rate limit", "rad/s")
    return specs
