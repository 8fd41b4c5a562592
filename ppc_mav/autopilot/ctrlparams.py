"""Every controller gain, bound, observer and saturation setting as a MAVLink
parameter, and back.

Names: ``PPC_<what>_<axis>`` with axis R, P, Y (roll, pitch, yaw), at most 16
characters. Setting one rebuilds the frozen controller parameters with that
one value changed; if the result is invalid (say, rho_inf above rho0) the set
is refused and nothing changes.
"""

from __future__ import annotations

import dataclasses

from ..control.baseline import BaselineParams
from ..control.params import PPCParams
from .params import INT32, REAL32, ParamSpec

AXES = "RPY"
BIG = 1e7


def _per_axis(prefix, values, lo, hi, doc, unit=""):
    return [ParamSpec(f"{prefix}_{a}", REAL32, float(v), lo, hi, f"{doc} ({'roll pitch yaw'.split()[i]})", unit)
            for i, (a, v) in enumerate(zip(AXES, values))]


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
        ParamSpec("PPC_LAW", INT32, 0 if p.law == "projection" else 1, 0, 1, "final law: 0 projection (48), 1 u = b^-1 w"),
    ]
    return specs


def apply_ppc(p: PPCParams, name: str, value) -> PPCParams:
    """``p`` with parameter ``name`` set to ``value`` (validated by the dataclasses)."""
    prefix, _, axis = name.rpartition("_")

    def with_axis(values):
        values = list(values)
        values[AXES.index(axis)] = float(value)
        return tuple(values)

    f, o, s = p.performance, p.observer, p.saturation
    if prefix == "PPC_K1":
        return dataclasses.replace(p, gains=(with_axis(p.gains[0]), p.gains[1]))
    if prefix == "PPC_K2":
        return dataclasses.replace(p, gains=(p.gains[0], with_axis(p.gains[1])))
    perf = {"PPC_RHO0": "rho0", "PPC_RHOINF": "rho_inf", "PPC_DECAY": "decay_per_s",
            "PPC_SIGLO": "sigma_lower", "PPC_SIGHI": "sigma_upper"}
    if prefix in perf:
        field = perf[prefix]
        return dataclasses.replace(p, performance=dataclasses.replace(f, **{field: with_axis(getattr(f, field))}))
    obs = {"PPC_OBS_NU": "nu", "PPC_OBS_K0": "k0", "PPC_OBS_GAM": "learning_rate", "PPC_OBS_KAP": "sigma_mod"}
    if prefix in obs:
        field = obs[prefix]
        return dataclasses.replace(p, observer=dataclasses.replace(o, **{field: with_axis(getattr(o, field))}))
    scalar_obs = {"PPC_OBS_THETA": ("tanh_width", float), "PPC_OBS_A": ("power_num", int), "PPC_OBS_B": ("power_den", int)}
    if name in scalar_obs:
        field, kind = scalar_obs[name]
        return dataclasses.replace(p, observer=dataclasses.replace(o, **{field: kind(value)}))
    if name == "PPC_SAT_EN":
        bound = s.bound if s.enabled else 1.0
        return dataclasses.replace(p, saturation=dataclasses.replace(s, enabled=bool(value), bound=bound))
    if name == "PPC_SAT_UB":
        return dataclasses.replace(p, saturation=dataclasses.replace(s, bound=float(value)))
    if name == "PPC_LAW":
        return dataclasses.replace(p, law="projection" if int(value) == 0 else "inverse")
    raise KeyError(name)


def baseline_specs(b: BaselineParams) -> list[ParamSpec]:
    specs = []
    specs += _per_axis("BL_ANG_P", b.angle_p, 1e-6, 1e4, "baseline angle P", "1/s")
    specs += _per_axis("BL_RATE_P", b.rate_p, 1e-6, 1e5, "baseline rate P", "1/s")
    specs += _per_axis("BL_RATE_I", b.rate_i, 0.0, 1e5, "baseline rate I", "1/s^2")
    specs += _per_axis("BL_RATE_D", b.rate_d, 0.0, 1e3, "baseline rate D")
    specs += _per_axis("BL_RATE_MAX", b.rate_limit_rad_s, 1e-6, 100.0, "baseline rate limit", "rad/s")
    return specs


def apply_baseline(b: BaselineParams, name: str, value) -> BaselineParams:
    prefix, _, axis = name.rpartition("_")
    field = {"BL_ANG_P": "angle_p", "BL_RATE_P": "rate_p", "BL_RATE_I": "rate_i",
             "BL_RATE_D": "rate_d", "BL_RATE_MAX": "rate_limit_rad_s"}[prefix]
    values = list(getattr(b, field))
    values[AXES.index(axis)] = float(value)
    return dataclasses.replace(b, **{field: tuple(values)})
