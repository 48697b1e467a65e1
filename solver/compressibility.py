"""Weakly-compressible checks of sec. 3, 4.4 and 4.5: the c0 criterion and Table 3 limits."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from solver.case import Case
from solver.scaling import Froude


@dataclass(frozen=True)
class Limits:
    """At the simulated scale [SI]; ``ship()`` gives them at the reported scale."""

    u_max: float  # estimated max fluid speed sqrt(g H) [m/s]
    dp_max: float  # estimated max pressure variation rho g H [Pa]
    c0_min: float  # eq. (3): max(10 U_max, 10 sqrt(dp_max / rho)) [m/s]
    c0: float  # the case's c0 [m/s]
    p_reliable: float  # P(drho/rho = limits.wc_drho, 1 %) = wc_drho rho c0^2 [Pa]
    u_impact: float  # [m/s]
    p_hammer: float  # rho c0 U_impact [Pa]
    p_cap: float  # peaks above this are capped (50 bar ship, sec. 5.2) [Pa]

    @property
    def ok(self) -> bool:
        return self.c0 >= self.c0_min * (1 - 1e-9)

    def as_dict(self, lam: float) -> dict:
        fr = Froude(lam)
        d = {f"{k}_simulated": v for k, v in asdict(self).items()}
        for k in ("u_max", "c0_min", "c0", "u_impact"):
            d[f"{k}_ship"] = getattr(self, k) * fr.velocity
        for k in ("dp_max", "p_reliable", "p_hammer", "p_cap"):
            d[f"{k}_ship"] = getattr(self, k) * fr.pressure
        d["units"] = "m/s and Pa; *_ship Froude-scaled with lambda = %g" % lam
        d["c0_criterion_met"] = self.ok
        return d


#: sec. 5.2: peaks above 50 bar at ship scale are capped
CAP_SHIP = 50.0e5


def limits(case: Case) -> Limits:
    f = case.fluid
    H = case.water_depth
    u = math.sqrt(f.g * H)
    dp = f.rho0 * f.g * H
    c0_min = max(10 * u, 10 * math.sqrt(dp / f.rho0))
    u_imp = case.limits.U_impact if case.limits.U_impact is not None else u
    return Limits(u, dp, c0_min, f.c0, case.limits.wc_drho * f.rho0 * f.c0**2, u_imp, f.rho0 * f.c0 * u_imp,
                  CAP_SHIP / Froude(case.output.report_scale).pressure)


def wc_warnings(max_drho: float | None, max_mach: float | None, wc_drho: float | None,
                wc_mach: float | None) -> list[str]:
    """What a run that passed its weakly-compressible limits (case ``[limits]`` wc_drho,
    wc_mach) must say at its end, in its statistics and its report."""
    out = []
    if max_drho is not None and wc_drho is not None and max_drho > wc_drho:
        out.append(f"max |drho/rho| = {max_drho:.3g} passed the weakly-compressible limit limits.wc_drho = {wc_drho:g}: "
                   f"the fluid was compressed beyond what the model represents; the impact pressures are not "
                   f"reliable (raise fluid.c0 or refine)")
    if max_mach is not None and wc_mach is not None and max_mach > wc_mach:
        out.append(f"max Mach = {max_mach:.3g} passed the weakly-compressible limit limits.wc_mach = {wc_mach:g}: "
                   f"the flow was too fast for the model's speed of sound (raise fluid.c0)")
    return out


def warning(case: Case) -> str | None:
    lim = limits(case)
    if lim.ok:
        return None
    fr = Froude(case.output.report_scale)
    return (f"warning: fluid.c0 = {lim.c0:.4g} m/s is below the weakly-compressible bound of eq. (3), "
            f"max(10 sqrt(g H), 10 sqrt(dp/rho)) = {lim.c0_min:.4g} m/s (simulated scale; "
            f"{lim.c0 * fr.velocity:.4g} < {lim.c0_min * fr.velocity:.4g} m/s at ship scale)")
