"""The POT engine on synthetic signals with known impacts, and the statistics of eq. (8)
and Tables 4-6 against hand-worked examples. Tolerances: times to one sample (dt = 1 ms)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats as sps

from services.analytics import stats
from services.analytics.pot import PotConfig, PotEngine, ProbeSetup, probe_group

DT = 1e-3
THR = 2500.0
CFG = PotConfig(threshold=THR, min_separation=0.1, lookback=0.2, max_duration=5.0, lowpass_tau=0.5, warmup=1.0,
                p_cap=100_000.0, p_reliable=40_000.0, p_hammer=60_000.0)


def tri(t, t_peak, p, rise, decay):
    """A triangular impact: 0 -> p over ``rise``, p -> 0 over ``decay``."""
    up = np.clip((t - (t_peak - rise)) / rise, 0, 1)
    down = np.clip(1 - (t - t_peak) / decay, 0, 1)
    return np.where(t <= t_peak, p * up, p * down)


def run(signal: np.ndarray, setups=None, batches=(997,), cfg=CFG):
    n, P = signal.shape
    eng = PotEngine(cfg, setups or [ProbeSetup(f"P{j}", "none", 0.0) for j in range(P)], DT)
    t = np.arange(n) * DT
    step = np.arange(n)
    out, a, k = [], 0, 0
    while a < n:
        b = min(n, a + batches[k % len(batches)])
        out += eng.feed(step[a:b], t[a:b], signal[a:b])
        a, k = b, k + 1
    return out + eng.finish(), eng


def test_isolated_impacts_peaks_times_rise_decay():
    t = np.arange(6000) * DT
    shapes = [(1.5, 10_000.0, 0.010, 0.015), (2.7, 6_000.0, 0.004, 0.020), (4.4, 30_000.0, 0.020, 0.008)]
    rng = np.random.default_rng(0)
    noise = 300.0  # bounded: |noise| <= 300 Pa
    sig = sum(tri(t, *s) for s in shapes) + noise / 3 * rng.standard_normal(len(t)).clip(-3, 3)
    imps, _ = run(sig[:, None])
    assert len(imps) == 3
    for imp, (tp, p, rise, decay) in zip(imps, shapes):
        assert abs(imp.t_peak - tp) <= DT and abs(imp.p_max - p) <= noise
        # a crossing moves by at most noise / slope on top of the one-sample resolution
        for got, want, slope in ((imp.rise_half, rise / 2, p / rise), (imp.decay_half, decay / 2, p / decay),
                                 (imp.rise_threshold, rise * (1 - THR / p), p / rise),
                                 (imp.decay_threshold, decay * (1 - THR / p), p / decay)):
            assert got is not None and abs(got - want) <= DT + noise / slope, (imp, got, want)
        assert imp.flags == []


def test_noise_free_exact_to_one_sample():
    t = np.arange(3000) * DT
    sig = tri(t, 1.5, 8000.0, 0.012, 0.020)
    (imp,), _ = run(sig[:, None])
    assert imp.step == 1500 and imp.p_max == 8000.0
    assert imp.rise_half == pytest.approx(0.006, abs=1e-12) and imp.decay_half == pytest.approx(0.010, abs=1e-12)
    assert imp.rise_threshold == pytest.approx(0.012 * (1 - THR / 8000), abs=1e-12)
    assert imp.duration == pytest.approx((0.012 + 0.020) * (1 - THR / 8000), abs=1e-12)


def test_adjacent_impacts_declustered():
    t = np.arange(5000) * DT
    close = tri(t, 1.50, 8000.0, 0.01, 0.01) + tri(t, 1.56, 9000.0, 0.01, 0.01)  # 60 ms apart < 100 ms
    apart = tri(t, 3.0, 8000.0, 0.01, 0.01) + tri(t, 3.3, 9000.0, 0.01, 0.01)  # 300 ms apart
    imps, _ = run((close + apart)[:, None])
    assert [round(i.t_peak, 3) for i in imps] == [1.56, 3.0, 3.3]
    assert imps[0].p_max == 9000.0 and imps[0].duration > 0.06


def test_hydrostatic_offset_subtracted_for_low_probes():
    t = np.arange(3000) * DT
    static = 6000.0  # above the threshold on its own
    low = static + tri(t, 1.5, 4000.0, 0.01, 0.01)
    high = tri(t, 2.0, 4000.0, 0.01, 0.01)
    setups = [ProbeSetup("LC P1", "hydrostatic", static), ProbeSetup("T P1", "hydrostatic", 0.0)]
    imps, _ = run(np.column_stack([low, high]), setups)
    assert [(i.probe, round(i.t_peak, 3)) for i in imps] == [("LC P1", 1.5), ("T P1", 2.0)]
    assert imps[0].p_max == pytest.approx(4000.0) and imps[0].p_total == pytest.approx(10000.0)
    assert imps[0].p_static == static
    # without the subtraction the low probe is "in an impact" the whole time
    imps2, _ = run(np.column_stack([low, high]), [ProbeSetup("LC P1", "none", 0.0), setups[1]])
    lc = [i for i in imps2 if i.probe == "LC P1"]
    assert len(lc) == 1 and lc[0].duration > 2.9 and lc[0].p_max == pytest.approx(10000.0)


def test_lowpass_follows_a_slow_quasi_static_load():
    t = np.arange(12000) * DT
    amp, period = 1500.0, 6.0
    quasi = 3000.0 + amp * np.sin(2 * np.pi * t / period)  # a slow load above the threshold, never an impact
    sig = quasi + tri(t, 7.0, 5000.0, 0.01, 0.01)
    imps, _ = run(sig[:, None], [ProbeSetup("LC P1", "lowpass", 0.0)])
    assert len(imps) == 1 and abs(imps[0].t_peak - 7.0) <= DT
    lag = amp * (2 * np.pi / period * CFG.lowpass_tau)  # bound on the running mean's lag behind the load
    assert abs(imps[0].p_max - 5000.0) <= lag
    plain, _ = run(sig[:, None], [ProbeSetup("LC P1", "none", 0.0)])
    assert len(plain) == 3 and abs(plain[0].t_peak - 1.5) <= DT  # without it every crest of the load is an "impact"


def test_cap_limits_and_warmup_flags():
    t = np.arange(4000) * DT
    sig = tri(t, 0.5, 5000.0, 0.01, 0.01) + tri(t, 2.0, 150_000.0, 0.01, 0.01) + tri(t, 3.0, 50_000.0, 0.01, 0.01)
    imps, _ = run(sig[:, None])
    assert [i.flags for i in imps] == [["warmup"], ["capped", "beyond_reliable", "beyond_hammer"], ["beyond_reliable"]]
    assert imps[1].p_max == 100_000.0 and imps[1].p_max_raw == 150_000.0


def test_batches_and_restore_do_not_change_the_result():
    rng = np.random.default_rng(5)
    t = np.arange(20000) * DT
    sig = np.column_stack([sum(tri(t, tp, rng.uniform(3e3, 3e4), 0.01, 0.01) for tp in rng.uniform(0.5, 19.5, 25))
                           + 400 * rng.standard_normal(len(t)) for _ in range(3)])
    ref, _ = run(sig, batches=(20000,))
    for b in ((1,), (7, 256, 3), (1000,)):
        got, _ = run(sig, batches=b)
        assert [i.as_dict() for i in got] == [i.as_dict() for i in ref]
    # stop half way, save, restore into a fresh engine (the service's restart), go on
    setups = [ProbeSetup(f"P{j}", "none", 0.0) for j in range(3)]
    e1 = PotEngine(CFG, setups, DT)
    first = e1.feed(np.arange(10000), t[:10000], sig[:10000])
    e2 = PotEngine(CFG, setups, DT)
    e2.restore(json.loads(json.dumps(e1.state())))
    again = e2.feed(np.arange(9000, 20000), t[9000:], sig[9000:])  # overlapping steps are skipped
    assert [i.as_dict() for i in first + again + e2.finish()] == [i.as_dict() for i in ref]


def test_probe_group():
    assert [probe_group(n) for n in ("LC P6", "T2", "BHD P1", "UC P3")] == ["LC", "T", "BHD", "UC"]


# ---- statistics -------------------------------------------------------------------------
def test_eq8_ties_share_one_probability():
    levels, e = stats.exceedance([2.0, 1.0, 3.0, 2.0])
    assert levels.tolist() == [1.0, 2.0, 3.0]
    assert e.tolist() == pytest.approx([1 - 1 / 5, 1 - 3 / 5, 1 - 4 / 5])
    levels, e = stats.exceedance([50.0] * 3)
    assert levels.tolist() == [50.0] and e.tolist() == pytest.approx([0.25])
    assert len(stats.exceedance([])[0]) == 0


def test_k_and_m_averages_as_tables_4_6():
    p = [5.0, 1.0, 4.0, 2.0, 3.0]
    assert stats.k_ave(p, 3) == 4.0 and stats.k_ave(p, 5) == 3.0 and stats.k_ave(p, 10) == 0.0
    assert stats.m_ave(p, 3) == 5.0 and stats.m_ave(p, 5) == 5.0 and stats.m_ave(p, 10) == 0.0
    p16 = np.linspace(1.0, 16.0, 16)  # the spec's check: n = 16 -> M-Ave 3 = K-Ave 5
    assert stats.m_ave(p16, 3) == stats.k_ave(p16, 5) == 14.0
    p8 = [1, 2, 3, 4, 5, 6, 7, 8]  # Table 4's BHD P1 shape: n = 8
    assert stats.m_ave(p8, 3) == 7.5 and stats.m_ave(p8, 5) == 8.0 and stats.m_ave(p8, 10) == 0.0
    assert stats.k_ave(p8, 10) == 0.0
    assert stats.k_ave([], 3) == 0.0 and stats.m_ave([], 3) == 0.0


def test_gpd_fit_recovers_a_known_distribution():
    c, scale, u = 0.2, 2.0, 1.25
    x = u + sps.genpareto.rvs(c, scale=scale, size=3000, random_state=np.random.default_rng(7))
    g = stats.gpd(x, u, e_target=0.01, impacts_per_storm=500, times=np.arange(len(x)), bootstrap=100)
    assert abs(g.shape - c) < 0.07 and abs(g.scale / scale - 1) < 0.08
    true_pe = u + sps.genpareto.isf(0.01, c, scale=scale)
    true_mpm = u + sps.genpareto.isf(1 / 500, c, scale=scale)
    assert g.p_at_e_ci[0] <= true_pe <= g.p_at_e_ci[1], (g, true_pe)
    assert g.mpm_3h == pytest.approx(true_mpm, rel=0.15) and g.convergence < 0.1
    assert stats.gpd(x[:5], u) is None
    assert math.isfinite(g.p_at_e)
