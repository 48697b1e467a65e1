"""The headline (issue 16): per probe n, max, P at E = 1 %, the most probable 3-hour maximum
with its 90 % interval, convergence and a plain verdict, the reliability flag counts, the
same without the flagged impacts; the GPD fit checked against an independent L-moment
implementation (lmoments3) and scipy's maximum likelihood; ``slosh pot`` on a record with
many impacts of known peaks (tests/services/synthetic.py ``many_impacts``), through the real
CLI and a real probes.h5."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from services.analytics import headline, stats
from services.wire.models import StatsMsg
from tests.services import synthetic

SLOSH = str(Path(sys.executable).parent / "slosh")


def gpd_sample(xi: float, n: int, seed: int, sigma: float = 1.0) -> np.ndarray:
    return sps.genpareto.rvs(xi, scale=sigma, size=n, random_state=seed)


@pytest.mark.parametrize("xi", [-0.1, 0.1, 0.3])
def test_pwm_fit_equals_lmoments3(xi):
    """Our closed-form probability-weighted moments against lmoments3's sample L-moments
    (Hosking's GPA with its lower bound at 0: k = l1/l2 - 2, alpha = (1 + k) l1)."""
    import lmoments3 as lm  # pinned in the test extras
    x = gpd_sample(xi, 400, seed=7)
    l1, l2 = lm.lmom_ratios(x, nmom=2)
    k = l1 / l2 - 2
    got_xi, got_sigma = stats._fit(x)
    assert got_xi == pytest.approx(-k, rel=1e-10, abs=1e-12)
    assert got_sigma == pytest.approx((1 + k) * l1, rel=1e-10)


@pytest.mark.parametrize("xi", [0.0, 0.2, 0.35])
def test_pwm_and_maximum_likelihood_agree_and_recover_the_shape(xi):
    g = stats.gpd(1.25 + gpd_sample(xi, 3000, seed=3), 1.25, impacts_per_storm=5000, bootstrap=100)
    assert g.method == "pwm" and g.warnings == []
    assert g.pwm[0] == pytest.approx(xi, abs=0.06) and g.ml[0] == pytest.approx(xi, abs=0.06)
    true_pe = 1.25 + sps.genpareto.isf(0.01, xi)
    assert g.p_at_e_ci[0] <= true_pe <= g.p_at_e_ci[1]
    assert g.p_at_e_ml == pytest.approx(g.p_at_e, rel=0.05)


def test_near_the_pwm_limit_warns_and_beyond_it_maximum_likelihood_takes_over():
    near = stats.gpd(1.0 + gpd_sample(0.45, 3000, seed=5), 1.0, impacts_per_storm=5000, bootstrap=0)
    assert near.method == "pwm" and any("near the 0.5 limit" in w for w in near.warnings), near.warnings
    far = stats.gpd(1.0 + gpd_sample(0.8, 3000, seed=5), 1.0, impacts_per_storm=5000, bootstrap=20)
    assert far.method == "ml" and far.shape == pytest.approx(0.8, abs=0.08)
    assert any("maximum-likelihood fit is used" in w for w in far.warnings), far.warnings
    assert far.p_at_e == far.p_at_e_ml


def test_verdicts():
    fit = stats.gpd(1.0 + gpd_sample(0.1, 400, seed=1), 1.0, impacts_per_storm=900, times=np.arange(400), bootstrap=0)
    assert fit.convergence is not None
    h = stats.headline(np.ones(400), fit, record_h=0.4)
    word = "converged to 5%" if fit.convergence <= 0.05 else "not converged"
    assert h.verdict.startswith("record 0.4 h of 3 h: " + word)
    few = stats.headline(np.array([2.0, 3.0]), None, record_h=0.02)
    assert few.verdict == "record 0.02 h of 3 h: not converged (n < 10: no fit)"
    assert few.p_at_e is None and few.why["p_at_e"] == "n < 10: no fit" and few.max == 3.0
    none = stats.headline(np.array([]), None, record_h=0.02)
    assert none.max is None and none.why["max"] == "no impacts"


@pytest.fixture(scope="module")
def many(tmp_path_factory):
    run = tmp_path_factory.mktemp("many") / "run"
    truth = synthetic.many_impacts(run)
    r = subprocess.run([SLOSH, "pot", str(run), "--format", "json", "--bootstrap", "200"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return run, truth, StatsMsg.model_validate_json(r.stdout), r


def test_headline_on_a_record_with_many_impacts(many):
    run, truth, msg, r = many
    lim = synthetic.meta().limits
    lam = synthetic.CASE.output.report_scale
    assert msg.record_h_ship == pytest.approx((msg.time - msg.warmup) * lam ** 0.5 / 3600, rel=1e-9)
    rows = {x.probe: x for x in msg.rows}
    assert sum(x.count for x in msg.rows) == sum(len(v["peaks"]) for v in truth.values()) == msg.impacts
    true_pe = 1.25 + sps.genpareto.isf(0.01, synthetic.MANY_SHAPE, scale=synthetic.MANY_SCALE_BAR)
    for name, row in rows.items():
        h = row.headline
        t = truth.get(name)
        if t is None:
            assert h.n == 0 and h.max is None and h.why["max"] == "no impacts"
            continue
        assert h.n == len(t["peaks"]) and h.max == pytest.approx(t["peaks"].max(), rel=1e-9)
        assert row.flagged == {"capped": int((t["peaks"] > lim["p_cap"] * lam / 1e5).sum()),
                               "beyond_reliable": int((t["p_total"] > lim["p_reliable"]).sum()),
                               "beyond_hammer": int((t["p_total"] > lim["p_hammer"]).sum())}
        assert row.clean.n == h.n - int((t["p_total"] > lim["p_reliable"]).sum())
        if h.n < stats.MIN_FIT:
            assert h.p_at_e is None and h.mpm_3h is None and h.why["p_at_e"] == "n < 10: no fit"
            assert "not converged (n < 10: no fit)" in h.verdict
            continue
        # the fit: P(E = 1 %) of the drawn distribution inside the 90 % interval, the 3-hour
        # maximum beyond it (thousands of impacts per storm), maximum likelihood as a cross-check
        assert h.p_at_e_ci[0] <= true_pe <= h.p_at_e_ci[1], (name, h)
        assert h.mpm_3h > h.p_at_e and h.mpm_3h_ci[0] <= h.mpm_3h <= h.mpm_3h_ci[1]
        assert row.gpd_method == "pwm" and row.p_at_e_ml is not None
        assert h.verdict.startswith(f"record {msg.record_h_ship:.2g} h of 3 h: ")
    big = rows["BHD P4"].headline
    assert big.p_at_e == pytest.approx(true_pe, rel=0.15)


def test_pot_prints_the_headline_with_reasons_table_csv(many):
    run, truth, msg, _ = many
    out = subprocess.run([SLOSH, "pot", str(run), "--bootstrap", "0"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert text.splitlines()[0] == headline.summary_line(msg)
    for c in headline.columns(msg):
        assert c in text
    assert "n < 10: no fit" in text and "no impacts: " in text and "without the flagged impacts" in text
    assert "record 0.22 h of 3 h" in text and "Tables 4-6 layout" in text and headline.TABLE_FOOTNOTE in text
    sw9 = next(r for r in msg.rows if r.probe == "SW P9")
    line = next(ln for ln in text.splitlines() if ln.startswith("SW P9 "))
    assert [c for c in headline.cells(sw9, msg) if c not in line] == []
    assert f"no impacts: {', '.join(r.probe for r in msg.rows if not r.count)}" in text

    c = subprocess.run([SLOSH, "pot", str(run), "--bootstrap", "0", "--format", "csv"], capture_output=True, text=True)
    rows = list(csv.DictReader(io.StringIO(c.stdout)))
    assert [r["probe"] for r in rows] == [r.probe for r in msg.rows]
    sw9 = next(r for r in rows if r["probe"] == "SW P9")
    assert sw9["p_at_e"] == "" and sw9["mpm_3h"] == "" and "p_at_e: n < 10: no fit" in sw9["why"]
    assert int(sw9["n"]) == len(truth["SW P9"]["peaks"])
    j = json.loads(subprocess.run([SLOSH, "pot", str(run), "--bootstrap", "0", "--format", "json"],
                                  capture_output=True, text=True).stdout)
    sw9 = next(r for r in j["rows"] if r["probe"] == "SW P9")
    assert sw9["headline"]["p_at_e"] is None and sw9["headline"]["why"]["p_at_e"] == "n < 10: no fit"


def test_pot_and_report_keep_out_of_the_live_outputs_and_recordings(tmp_path):
    run = tmp_path / "run"
    synthetic.play([__import__("solver.sink", fromlist=["HDF5Sink"]).HDF5Sink(run)], 3000)
    r = subprocess.run([SLOSH, "pot", str(run), "--bootstrap", "0"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (run / "pot" / "stats.json").exists() and not (run / "analytics").exists()
    # a directory of the live service (its SQLite record) is refused unless asked
    live = run / "analytics"
    live.mkdir()
    (live / "impacts.sqlite").write_bytes(b"")
    r = subprocess.run([SLOSH, "pot", str(run), "--bootstrap", "0", "--out", str(live)], capture_output=True, text=True)
    assert r.returncode == 2 and "live analytics service" in r.stderr and not (live / "stats.json").exists()
    r = subprocess.run([SLOSH, "pot", str(run), "--bootstrap", "0", "--out", str(live), "--overwrite"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and (live / "stats.json").exists()
    r = subprocess.run([SLOSH, "report", str(run), "--bootstrap", "0"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    md = (run / "pot" / "report" / "report.md").read_text()
    assert "## Headline" in md and "P(E=1%) [90% CI]" in md and "record " in md


def test_a_run_past_its_weakly_compressible_limits_says_so(tmp_path):
    """The end of the run, run.json, and the statistics of `slosh pot` name the limit passed
    (limits set tiny here so a short dam break passes both)."""
    out = tmp_path / "run"
    r = subprocess.run([SLOSH, "run", "dam-break-2d", "--out", str(out), "--quiet", "--set", "time.t_end=0.05",
                        "--set", "limits.wc_drho=1e-5", "--set", "limits.wc_mach=1e-3"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["max_drho"] > 1e-5 and run["max_mach"] > 1e-3
    assert len(run["warnings"]) == 2 and "limits.wc_drho = 1e-05" in run["warnings"][0]
    assert "warning: max |drho/rho|" in r.stderr and "warning: max Mach" in r.stderr
    p = subprocess.run([SLOSH, "pot", str(out), "--threshold", "0.001bar", "--bootstrap", "0"], capture_output=True,
                       text=True)
    assert p.returncode == 0, p.stderr
    assert f"warning: {run['warnings'][0]}" in p.stdout and f"warning: {run['warnings'][1]}" in p.stdout
    st = json.loads((out / "pot" / "stats.json").read_text())
    assert st["warnings"] == run["warnings"]
    # inside the limits (the defaults, 1 % and 0.1, for this dam break): no warning
    quiet = tmp_path / "quiet"
    r = subprocess.run([SLOSH, "run", "dam-break-2d", "--out", str(quiet), "--quiet", "--set", "time.t_end=0.05"],
                       capture_output=True, text=True, timeout=600)
    summary = json.loads((quiet / "run.json").read_text())
    assert (summary["max_drho"] <= 0.01 and summary["max_mach"] <= 0.1) == (summary["warnings"] == []), summary
    assert ("warning: max" in r.stderr) == bool(summary["warnings"])


@pytest.mark.parametrize("case", [None, "lng-sw-2d-quick"], ids=["3d-unfolded", "2d-strip"])
def test_report_on_a_record_with_many_impacts(tmp_path, case):
    import h5py

    run = tmp_path / "run"
    first = next(iter(synthetic.many_impacts(run, case=case)))  # the probe with the most impacts
    r = subprocess.run([SLOSH, "report", str(run), "--bootstrap", "50", "--probes", f"{first}"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rep = run / "pot" / "report"
    for name in ("exceedance", "peak-sequences", "peak-vs-rise", "enlarged-impact", "wall-maps", "convergence",
                 "threshold-stability"):
        assert (rep / f"{name}.png").stat().st_size > 10_000 and (rep / f"{name}.svg").read_text().startswith("<?xml")
    md = (rep / "report.md").read_text()
    with h5py.File(run / "probes.h5", "r") as f:
        case_hash = f.attrs["case_hash"]
    for want in ("## Provenance", f"| case hash | {case_hash} |", "| code version | 0.1.0 |", "H_over_dr = ",
                 "| c0 [m/s, simulated] |", "h of the 3-hour storm", "## Headline", "## The GPD fits", "## Flagged impacts",
                 "## Tables 4-6 layout", "P(E) PWM / ML", "beyond_reliable"):
        assert want in md, want
    for ref in [ln.split("](")[1].rstrip(")") for ln in md.splitlines() if ln.startswith(("![", "([SVG]"))]:
        assert (rep / ref).exists(), ref
    bad = subprocess.run([SLOSH, "report", str(run), "--probes", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--probes: no probe 'nope'" in bad.stderr
