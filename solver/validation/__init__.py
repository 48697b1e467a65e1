"""`slosh validate`: the physics validation suite, its figures against their references.

Each validation case runs at a list of resolutions; ``--quick`` runs only the coarsest and
applies the stated tolerance there, ``--full`` runs them all (the convergence studies).
Results go to ``DIR/validation.json`` (per case: figure, value, reference, tolerance,
pass), ``DIR/report.md`` and one PNG per case.
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from solver.validation import dam_break as db
from solver.validation import standing_wave as sw


@dataclass
class Check:
    figure: str  # what is measured
    value: float
    reference: float | None
    tolerance: str  # the criterion, in words and numbers
    passed: bool
    unit: str = ""

    def __post_init__(self) -> None:  # numpy scalars in, JSON-ready scalars kept
        self.value = float(self.value)
        self.reference = None if self.reference is None else float(self.reference)
        self.passed = bool(self.passed)


@dataclass
class CaseResult:
    name: str
    description: str
    runs: list[dict] = field(default_factory=list)  # one per resolution: scheme, cost, figures
    checks: list[Check] = field(default_factory=list)
    plot: str = ""

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)


#: standing-wave resolutions (H/dr) and criteria, issue 34's decision 1: ``quick`` the
#: resolutions --quick runs, ``amplitude`` the floor of the amplitude after 10 periods by H/dr
#: (elsewhere reported), ``period_at`` where the period is checked (elsewhere reported)
STANDING_WAVE = {
    2: {"resolutions": (20, 40, 80), "quick": (40,), "amplitude": {20: 0.70, 40: 0.85}, "period_at": (20, 40, 80)},
    3: {"resolutions": (12, 16, 24), "quick": (12,), "amplitude": {16: 0.60}, "period_at": (12, 24)},
}
PERIODS = 10
PERIOD_TOL = 0.01


def standing_wave_case(dims: int, quick: bool, log, scheme: dict) -> tuple[CaseResult, dict]:
    spec = STANDING_WAVE[dims]
    res = spec["quick"] if quick else spec["resolutions"]
    T0 = sw.theory_period(dims)
    out = CaseResult(f"standing-wave-{dims}d",
                     f"first sloshing mode, free decay over {PERIODS} periods, {dims}D "
                     f"(B = {sw.TANKS[dims]['breadth']} m, H = {sw.TANKS[dims]['H']} m, A/H = {sw.AMPLITUDE_OVER_DEPTH})")
    series = {}
    for hdr in res:
        case = sw.make_case(dims, hdr, PERIODS, scheme)
        log(f"  {out.name}: H/dr {hdr}, h/dr {case.resolution.h_over_dr}, {case.n_steps} steps ...")
        d = sw.run_decay(case)
        fit = sw.fit_decay(d.t, d.a, T0)
        amp10 = math.exp(-fit.gamma * PERIODS * fit.period)
        nu_eq = sw.nu_equivalent(fit.gamma, dims, case.fluid.mu / case.fluid.rho0)
        sim_time = float(d.t[-1])
        out.runs.append({
            "H_over_dr": hdr, "scheme": _scheme(case), "particles": d.particles, "steps": d.steps,
            "period_s": float(fit.period), "period_error": float(fit.period / T0 - 1.0),
            "per_period_error": [float(p / T0 - 1.0) for p in fit.periods],
            "amplitude_after_10_periods": amp10, "gamma_per_s": float(fit.gamma), "nu_eq_m2_s": float(nu_eq),
            "cpu_s": d.cpu_s, "cpu_s_per_simulated_s": d.cpu_s / sim_time,
            "pair_evaluations_per_simulated_s": d.pair_evals / sim_time,
        })
        series[hdr] = (d.t / T0, d.a / d.a[0], fit)
        if hdr in spec["period_at"]:
            out.checks.append(Check(f"period error at H/dr {hdr}", fit.period / T0 - 1.0, 0.0,
                                    f"|T/T_linear - 1| <= {PERIOD_TOL:g}", abs(fit.period / T0 - 1.0) <= PERIOD_TOL))
        floor = spec["amplitude"].get(hdr)
        if floor is not None:
            out.checks.append(Check(f"amplitude after {PERIODS} periods at H/dr {hdr}", amp10, None,
                                    f">= {floor:g}", amp10 >= floor))
    if not quick:
        errs = [abs(r["period_error"]) for r in out.runs]
        out.checks.append(Check("period error does not grow as dr shrinks", errs[-1], errs[0],
                                "|error| at the finest <= |error| at the coarsest + 0.002",
                                errs[-1] <= errs[0] + 0.002))
        nus = [r["nu_eq_m2_s"] for r in out.runs]
        if dims == 2:
            ratios = [a / b if b > 0 else math.inf for a, b in zip(nus, nus[1:])]
            out.checks.append(Check("nu_eq ratio per halving of dr (smallest)", min(ratios), None, ">= 1.5",
                                    min(ratios) >= 1.5))
    return out, series


#: the dam break, issue 34's decision 2: the criteria on De Courcy et al. (2024)'s sensors at
#: ``rms_at`` (``rms_tol`` at every sensor, the RMS not growing from the coarser resolution, the
#: impact peak at 6 and 30 mm within ``peak_tol``), Buchner's arrival and plateau at every
#: resolution; the first is the quick one
BUCHNER = {"resolutions": (40, 80), "rms_at": 80, "rms_tol": 0.15, "arrival_tol": 0.1, "plateau_tol": 0.10,
           "peak_tol": 0.25, "peak_sensors": ("P1", "P2")}

#: per dims, the coarsest H/dr (H the water depth) at which the suite's criteria are stated:
#: 2D the damping of the standing wave at H/dr 40 (the dam break's criteria at H/dr 80 are about
#: convergence: the validated 2D resolution stays H/dr 40 while its H/dr 40 checks pass), 3D the
#: damping at H/dr 16. Every full built-in case runs at or above it with the default scheme
#: (tests/solver/test_builtin_cases.py); the -quick cases are plumbing and may be coarser.
VALIDATED_H_OVER_DR = {2: 40, 3: 16}


def buchner_case(quick: bool, log, scheme: dict) -> tuple[CaseResult, dict]:
    res = BUCHNER["resolutions"][:1] if quick else BUCHNER["resolutions"]
    exp, dsph, dc = db.reference()
    # the arrival against converged 2D solutions at the heights read: Marrone's H/dx 320 at 0.12 m and De
    # Courcy's at their sensors; Buchner's record (at 0.16 m) is reported: no converged 2D solution meets it
    # (Marrone's H/dx 320 at 0.12 m rises 0.05 after it, De Courcy's at 0.16 m 0.32 after)
    t_arr = db.arrival(exp[:, 0], exp[:, 1])
    t_arr_dsph = db.arrival(dsph[:, 0], dsph[:, 4])
    t_arr_dc = {k: db.arrival(dc[k][:, 0], dc[k][:, 1]) for k in db.DE_COURCY}
    plateau_exp = db.window_mean(exp[:, 0], exp[:, 1], db.PLATEAU)
    peak_dc = {k: db.impact_peak(dc[k][:, 0], dc[k][:, 1]) for k in BUCHNER["peak_sensors"]}
    out = CaseResult("buchner-p1", "dam break (column 1.2 x 0.6 m, tank 3.22 m, c0 50 m/s by eq. (3)), pressure on "
                     "the downstream wall. Criteria (issue 34, decision 2): at De Courcy et al. (2024)'s sensors (6, 30, "
                     "60, 160 mm, 8.4 mm faces; their delta-SPH at H/dx 400) the relative RMS of P* over t* "
                     f"{db.DC_HISTORY[0]:g}-{db.DC_HISTORY[1]:g} (uniform grid, the impact included) <= "
                     f"{BUCHNER['rms_tol']:g} at H/dr {BUCHNER['rms_at']} and not growing from H/dr 40, and the impact "
                     f"peak (P* averaged over {db.PEAK_WINDOW:g} in t*) at 6 and 30 mm within "
                     f"{100 * BUCHNER['peak_tol']:g} % of theirs at H/dr {BUCHNER['rms_at']}; at every resolution the arrival "
                     f"within {BUCHNER['arrival_tol']:g} in t* of converged 2D solutions at the same heights (De Courcy's "
                     "four sensors; P1, read at z = 0.2 H = 0.12 m where 2D simulations read Buchner's P1, against Marrone "
                     "et al. (2011)'s delta-SPH at H/dx 320) and the plateau within 10 % of Buchner (2002)'s experiment. "
                     "Reported: the arrival after Buchner's record, taken at 0.16 m, which no converged 2D solution meets. "
                     "Reported, no criterion: P1 against Marrone et al. (2011)'s delta-SPH at the same H/dx over heights "
                     "0.10-0.16 m. These references are single-resolution third-party digitisations. The H/dr 80 "
                     "criteria are about convergence: the validated 2D resolution for the LNG cases stays H/dr 40 as "
                     "long as its H/dr 40 checks pass. Probes read the wall's load; see solver/validation/dam_break.py")
    series = {}
    for hdr in res:
        case = db.buchner_case(hdr, scheme=scheme)
        log(f"  {out.name}: H/dr {hdr}, h/dr {case.resolution.h_over_dr}, {case.n_steps} steps ...")
        r = db.run_impact(case)
        t, p = r.t_star, r.p_star
        sim_time = case.time.t_end
        run = {"H_over_dr": hdr, "scheme": _scheme(case), "particles": r.particles, "steps": len(t),
               "arrival_t_star": db.arrival(t, p), "arrival_after_buchner": db.arrival(t, p) - t_arr,
               **{f"arrival_t_star_{1000 * z:g}mm": db.arrival(t, r.p_dc[:, j]) for j, z in enumerate(db.DE_COURCY.values())},
               "first_peak": db.window_max(t, p, db.FIRST_PEAK),
               "plateau": db.window_mean(t, p, db.PLATEAU), "dry_while_wet": r.dry_while_wet,
               **{f"rms_vs_de_courcy_{1000 * z:g}mm": db.rms_uniform(t, r.p_dc[:, j], dc[k][:, 0], dc[k][:, 1], db.DC_HISTORY)
                  for j, (k, z) in enumerate(db.DE_COURCY.items())},
               **{f"impact_peak_{1000 * db.DE_COURCY[k]:g}mm": db.impact_peak(t, r.p_dc[:, list(db.DE_COURCY).index(k)])
                  for k in BUCHNER["peak_sensors"]},
               "cpu_s": r.cpu_s, "cpu_s_per_simulated_s": r.cpu_s / sim_time,
               "pair_evaluations_per_simulated_s": r.pair_evals / sim_time}
        col = {40: 2, 80: 3}.get(hdr)
        if col is not None:
            band = [db.rms_relative(t, r.p_band[:, j], dsph[:, 0], dsph[:, col], db.HISTORY) for j in range(len(db.BAND))]
            run["rms_vs_delta_sph_band"] = band
            run["rms_vs_delta_sph_0.10-0.16m"] = f"{min(band):.3f}-{max(band):.3f}"
        out.runs.append(run)
        series[hdr] = (t, p, r.p_dc)
        out.checks.append(Check(f"arrival t* at 0.12 m at H/dr {hdr}", run["arrival_t_star"], t_arr_dsph,
                                f"|t* - t*_delta-SPH H/dx 320| <= {BUCHNER['arrival_tol']:g} (P* > {db.ARRIVAL_LEVEL:g})",
                                abs(run["arrival_t_star"] - t_arr_dsph) <= BUCHNER["arrival_tol"]))
        late = max(abs(run[f"arrival_t_star_{1000 * z:g}mm"] - t_arr_dc[k]) for k, z in db.DE_COURCY.items())
        out.checks.append(Check(f"arrival t* at De Courcy's four sensors at H/dr {hdr} (largest difference)", late, 0.0,
                                f"<= {BUCHNER['arrival_tol']:g} at each (P* > {db.ARRIVAL_LEVEL:g})",
                                late <= BUCHNER["arrival_tol"]))
        out.checks.append(Check(f"plateau mean P* (t* 3-5.5) at H/dr {hdr}", run["plateau"], plateau_exp,
                                f"within {100 * BUCHNER['plateau_tol']:g} % of the experiment",
                                abs(run["plateau"] / plateau_exp - 1) <= BUCHNER["plateau_tol"]))
        out.checks.append(Check(f"zero readings while a particle within h presses on the wall, H/dr {hdr}", r.dry_while_wet, 0, "= 0",
                                r.dry_while_wet == 0))
        if hdr == BUCHNER["rms_at"]:
            for k, z in db.DE_COURCY.items():
                v = run[f"rms_vs_de_courcy_{1000 * z:g}mm"]
                out.checks.append(Check(f"RMS vs De Courcy {k} ({1000 * z:g} mm) at H/dr {hdr}", v, None,
                                        f"<= {BUCHNER['rms_tol']:g}", v <= BUCHNER["rms_tol"]))
            for k in BUCHNER["peak_sensors"]:
                mm = f"{1000 * db.DE_COURCY[k]:g}"
                v = run[f"impact_peak_{mm}mm"]
                out.checks.append(Check(f"impact peak at {mm} mm at H/dr {hdr}", v, peak_dc[k],
                                        f"within {100 * BUCHNER['peak_tol']:g} % of De Courcy's",
                                        abs(v / peak_dc[k] - 1) <= BUCHNER["peak_tol"]))
    if len(out.runs) >= 2:
        a, b = out.runs[-2], out.runs[-1]
        for k, z in db.DE_COURCY.items():
            key = f"rms_vs_de_courcy_{1000 * z:g}mm"
            out.checks.append(Check(f"RMS vs De Courcy {k} from H/dr {a['H_over_dr']} to {b['H_over_dr']}", b[key], a[key],
                                    "not growing (<= the coarser's)", b[key] <= a[key]))
    return out, series


def martin_moyce_case(quick: bool, log, scheme: dict) -> tuple[CaseResult, dict]:
    res = (20,) if quick else (20, 40, 60)
    out = CaseResult("martin-moyce", "dam break surge front Z = x/a against T = t sqrt(2g/a), Martin & Moyce "
                     "(1952) Table 2, up to T = 2.5 (built-in dam-break-2d, a = 1 m); pass criterion at a/dr 20 only")
    series = {}
    for aodr in res:
        log(f"  {out.name}: a/dr {aodr} ...")
        t0 = time.process_time()
        T, Z, rms = db.martin_moyce_front(aodr, scheme)
        out.runs.append({"a_over_dr": aodr, "rms_front_error": rms, "cpu_s": time.process_time() - t0})
        series[aodr] = (T, Z)
        if aodr == 20:
            out.checks.append(Check("RMS relative front error at a/dr 20", rms, None, "<= 0.10", rms <= 0.10))
    return out, series


def _scheme(case) -> dict:
    r = case.resolution
    return {"kernel": r.kernel, "h_over_dr": r.h_over_dr, "riemann": r.riemann, "limiter": r.limiter,
            "wall": r.wall, "shifting": r.shifting, "collisions": r.collisions, "collisions_part": r.collisions_part,
            "balance": r.balance, "consistency": r.consistency, "c0": case.fluid.c0, "cfl": r.cfl}


def run_suite(out_dir: Path, quick: bool, log=print, cases: tuple[str, ...] | None = None,
              scheme: dict | None = None) -> list[CaseResult]:
    """Run the suite, write validation.json, report.md and the plots; return the results.

    ``scheme`` overrides resolution fields of every case (kernel, h_over_dr, riemann, limiter,
    wall...): the sweep runs the same suite around the defaults.
    """
    scheme = dict(scheme or {})
    from solver.validation import plots

    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.time()
    suite = {
        "standing-wave-2d": lambda: (standing_wave_case(2, quick, log, scheme),
                                     lambda s, path: plots.standing_wave(s, 2, sw.theory_period(2), path)),
        "standing-wave-3d": lambda: (standing_wave_case(3, quick, log, scheme),
                                     lambda s, path: plots.standing_wave(s, 3, sw.theory_period(3), path)),
        "buchner-p1": lambda: (buchner_case(quick, log, scheme), lambda s, path: plots.buchner(s, *db.reference(), path)),
        "martin-moyce": lambda: (martin_moyce_case(quick, log, scheme), plots.martin_moyce),
    }
    unknown = set(cases or ()) - set(suite)
    if unknown:
        raise ValueError(f"unknown validation case(s) {sorted(unknown)}; the cases are {sorted(suite)}")
    for name, make in suite.items():
        if cases and name not in cases:
            continue
        (res, series), plot = make()
        res.plot = f"{name}.png"
        plot(series, out_dir / res.plot)
        results.append(res)
    wall = time.time() - t0
    meta = {"mode": "quick" if quick else "full", "scheme_overrides": scheme, "wall_time_s": wall, "machine": platform.platform(),
            "processor": platform.processor() or platform.machine()}
    (out_dir / "validation.json").write_text(json.dumps(
        {"meta": meta, "cases": [dict(asdict(r), passed=r.passed) for r in results]}, indent=2) + "\n")
    (out_dir / "report.md").write_text(report_markdown(results, meta))
    return results


def report_markdown(results: list[CaseResult], meta: dict) -> str:
    lines = [f"# Validation report ({meta['mode']})", "",
             f"`slosh validate --{meta['mode']}`" + "".join(f" --scheme {k}={v}" for k, v in meta["scheme_overrides"].items())
             + f": {meta['wall_time_s']:.0f} s wall on {meta['machine']}.", "",
             "| case | figure | value | reference | tolerance | pass |", "|---|---|---|---|---|---|"]
    for r in results:
        for c in r.checks:
            ref = "" if c.reference is None else f"{c.reference:.4g}"
            lines.append(f"| {r.name} | {c.figure} | {c.value:.4g} | {ref} | {_cell(c.tolerance)} | "
                         f"{'pass' if c.passed else '**FAIL**'} |")
    for r in results:
        lines += ["", f"## {r.name}", "", r.description, "", f"![{r.name}]({r.plot})", ""]
        keys = [k for k in r.runs[0] if k not in ("scheme", "per_period_error") and not isinstance(r.runs[0][k], list)]
        lines += ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        for u in r.runs:
            lines.append("| " + " | ".join(_fmt(u[k]) for k in keys) + " |")
        for u in r.runs:
            if "scheme" in u:
                lines.append(f"\n{_run_label(u)}: scheme {u['scheme']}")
            if "per_period_error" in u:
                per = ", ".join(f"{100 * e:+.2f}" for e in u["per_period_error"])
                lines.append(f"per-period errors [%]: {per}")
    return "\n".join(lines) + "\n"


def _cell(text: str) -> str:
    """A Markdown table cell: a literal | (as in |T/T_linear - 1|) would end the cell."""
    return text.replace("|", "\\|")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _run_label(u: dict) -> str:
    return ", ".join(f"{k} {u[k]}" for k in ("H_over_dr", "a_over_dr") if k in u)
