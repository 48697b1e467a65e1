"""A synthetic run for the analytics tests: the 40 probes and limits of the LNG IW quick
case, hydrostatic offsets, noise, and known triangular impacts, handed to real sinks
(the HDF5 sink writes probes.h5, the Zenoh sink streams it) exactly as the run loop does."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from solver import compressibility
from solver.library import load_case
from solver.sink import ProbeBatch, RunMeta, Snapshot, Status

CASE = load_case("lng-iw-quick")
DT = 2e-4  # [s, model]


def signals(n_steps: int, seed: int = 3, n_impacts: int | None = None) -> tuple[np.ndarray, np.ndarray, list[tuple[int, float]]]:
    """(time, pressure[n, 40], impacts as (probe index, peak time)) at the simulated scale."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps) * DT
    c = CASE
    surface = min(v[1] for v in c.tank.vertices) + c.water.H
    z = np.array([p.position[2] for p in c.probes])
    static = c.fluid.rho0 * c.fluid.g * np.maximum(0.0, surface - z)
    p = static + 150.0 * rng.standard_normal((n_steps, len(z))).clip(-3, 3)
    hits = []
    for _ in range(3 * len(z) // 4 if n_impacts is None else n_impacts):
        j, tp = int(rng.integers(len(z))), float(rng.uniform(0.05, t[-1] - 0.05))
        amp, rise, decay = rng.uniform(3e3, 1.2e5), rng.uniform(5e-4, 3e-3), rng.uniform(5e-4, 4e-3)
        up = np.clip((t - (tp - rise)) / rise, 0, 1)
        down = np.clip(1 - (t - tp) / decay, 0, 1)
        p[:, j] += np.where(t <= tp, amp * up, amp * down)
        hits.append((j, tp))
    return t, p, hits


def _xyz(v) -> list[float]:
    return [0.0, *v] if len(v) == 2 else list(v)  # a 2D case's (y, z) in the tank frame (x = 0)


def meta(dt: float = DT, c=CASE) -> RunMeta:
    lim = compressibility.limits(c)
    pos = np.array([_xyz(p.position) for p in c.probes])
    nrm = np.array([_xyz(p.normal) for p in c.probes])
    return RunMeta(c.resolved_dict(), c.case_hash(), 3, 1000, dt, [p.name for p in c.probes], pos, nrm, 0,
                   {"p_reliable": lim.p_reliable, "p_hammer": lim.p_hammer, "p_cap": lim.p_cap})


#: impacts per probe of the many-impact record (probe index -> count); the rest have none
MANY = {3: 320, 7: 160, 12: 60, 20: 24, 25: 9, 31: 2}
MANY_DT = 1e-3  # [s, model]
MANY_SHAPE, MANY_SCALE_BAR = 0.2, 1.0  # the peaks over 1.25 bar (ship scale) are GPD(0.2, 1 bar)


def many_impacts(out: Path, seed: int = 5, case: str | None = None) -> dict[str, dict]:
    """A ``probes.h5`` with many impacts (``MANY``) of known GPD-distributed peaks, for the
    headline and the report's figures: noise-free hydrostatic probes plus triangular
    impacts whose peak falls on a sample, so each impact's P_max is its drawn peak exactly.
    Returns per probe name: ``peaks`` [bar ship], ``t`` [s model] and ``p_total`` [Pa model].
    ``case``: another built-in case's probes and limits (default lng-iw-quick, 3D), the
    counts of ``MANY`` spread over its probes."""
    from solver.sink import HDF5Sink

    rng = np.random.default_rng(seed)
    c = CASE if case is None else load_case(case)
    many = MANY if case is None else dict(zip(range(0, len(c.probes), max(1, len(c.probes) // len(MANY))),
                                              MANY.values()))
    lam = c.output.report_scale
    spacing = 0.35  # [s, model]: far beyond the 1 s ship (0.14 s model) declustering window
    t_end = c.time.warmup + spacing * (max(many.values()) + 2)
    n = int(round(t_end / MANY_DT)) + 1
    t = np.arange(n) * MANY_DT
    surface = min(v[1] for v in c.tank.vertices) + c.water.H
    z = np.array([p.position[-1] for p in c.probes])
    static = c.fluid.rho0 * c.fluid.g * np.maximum(0.0, surface - z)
    p = np.tile(static, (n, 1))
    truth = {}
    for j, count in many.items():
        slots = rng.choice(max(many.values()), size=count, replace=False)
        tp = np.round((c.time.warmup + spacing * (1 + np.sort(slots)) + rng.uniform(-0.05, 0.05, count)) / MANY_DT)
        peaks = 1.25 + rng.pareto(1 / MANY_SHAPE, count) * MANY_SCALE_BAR / MANY_SHAPE  # GPD(xi, sigma) = sigma/xi Lomax(1/xi)
        for k, bar in zip(tp.astype(int), peaks):
            amp = bar * 1e5 / lam
            rise, decay = int(rng.integers(4, 15)), int(rng.integers(5, 25))
            p[k - rise:k + 1, j] += amp * np.linspace(0, 1, rise + 1)
            p[k:k + decay + 1, j] = static[j] + amp * np.linspace(1, 0, decay + 1)
        names = c.probes[j].name
        truth[names] = {"peaks": peaks, "t": tp * MANY_DT, "p_total": peaks * 1e5 / lam + static[j]}
    sink = HDF5Sink(out)
    sink.on_start(meta(MANY_DT, c))
    for a in range(0, n, 8192):
        b = slice(a, min(n, a + 8192))
        sink.on_probes(ProbeBatch(0, np.arange(b.start, b.stop), t[b], p[b], np.zeros((b.stop - b.start, 6))))
    sink.on_finish({"state": "completed", "steps": n - 1, "simulated_time_s": t[-1], "wall_time_s": 0.0, "epoch": 0})
    return truth


def play(sinks, n_steps: int, steps_per_s: float | None = None, batch: int = 256, n_impacts: int | None = None,
         snapshot_every: int = 0, points: int = 1000) -> int:
    """on_start, probe batches (paced at ``steps_per_s`` of wall time), a snapshot every
    ``snapshot_every`` batches, status, on_finish; the number of snapshots."""
    t, p, _ = signals(n_steps, n_impacts=n_impacts)
    rng = np.random.default_rng(11)
    snaps = 0
    for s in sinks:
        s.on_start(meta())
    t0 = time.monotonic()
    for a in range(0, n_steps, batch):
        b = slice(a, min(n_steps, a + batch))
        steps = np.arange(b.start, b.stop)
        for s in sinks:
            s.on_probes(ProbeBatch(0, steps, t[b], p[b], np.zeros((len(steps), 6))))
        if snapshot_every and (a // batch) % snapshot_every == 0:
            snap = Snapshot(0, int(steps[-1]), float(t[b][-1]), np.arange(points), rng.random((points, 3)) * 0.3,
                            rng.standard_normal((points, 3)), rng.random(points) * 5e3, np.full(points, 1e-6))
            for s in sinks:
                s.on_snapshot(snap)
            snaps += 1
        if steps_per_s:
            time.sleep(max(0.0, t0 + b.stop / steps_per_s - time.monotonic()))
    st = Status("completed", n_steps - 1, t[-1], DT, t[-1], 0.0, 0.0, 1000, 1, 0.0, 0.0, 0.0, 0.0)
    for s in sinks:
        s.on_status(st)
        s.on_finish({"state": "completed", "steps": n_steps - 1, "simulated_time_s": t[-1], "wall_time_s": 0.0,
                     "epoch": 0})
    return snaps


def bridge_rrd(record: Path, stats, out: Path, ticks: int = 12):
    """The viewer's bridge over a many-impact record, into the file ``out`` (as ``slosh mcap
    to-rrd`` writes one), streamed as a live job would be: the record's meta, its probe
    samples in 256-step batches, each impact as the engine closes it, ``ticks`` live
    statistics along the record (no bootstrap, as the live ticks), then ``stats`` (a
    ``slosh.v1.Stats``, e.g. `slosh pot`'s) as the final ones; no particles.
    Returns (out, the analysis, the meta, the probe samples sent)."""
    import rerun as rr

    from dashboards.blueprint import APP_ID
    from dashboards.bridge import Bridge, BridgeOptions, batcher
    from services.analytics.core import JobAnalysis, Settings
    from services.analytics.offline import open_record
    from services.publisher import StreamOptions, meta_message
    from services.wire import proto

    info, batches = open_record(record)
    job = JobAnalysis(info, Settings())
    opts = BridgeOptions(flush_s=None)
    rec = rr.RecordingStream(APP_ID, recording_id=stats.job, batcher_config=batcher(opts))
    rec.save(str(out))
    b = Bridge(rec, opts)
    wire_meta = meta_message(meta(MANY_DT), stats.job, StreamOptions(job=stats.job))
    b.handle("meta", wire_meta.encode())
    import h5py

    with h5py.File(Path(record) / "probes.h5", "r", locking=False) as f:
        every = max(1, len(f["step"]) // ticks)
    sent = seq = 0
    for step, t, p, epoch in batches:
        for a in range(0, len(step), 256):
            sl = slice(a, a + 256)
            b.handle("probes", proto.encode_probes(seq, epoch, step[sl], t[sl], p[sl]))
            seq += 1
            sent += len(step[sl])
            before = len(job.impacts)
            job.feed(step[sl], t[sl], p[sl], epoch)
            for k in range(before, len(job.impacts)):
                b.handle("impacts", job.impact_msg(job.impacts[k], k).encode())
            if sent // every != (sent - len(step[sl])) // every:
                b.handle("stats", job.stats_msg(stats.job, job.rows(bootstrap=0, ml=False), final=False).encode())
    before = len(job.impacts)
    job.finish()
    for k in range(before, len(job.impacts)):
        b.handle("impacts", job.impact_msg(job.impacts[k], k).encode())
    b.handle("stats", stats.encode())
    b.close()
    rec.flush()
    rec.disconnect()
    return out, job, wire_meta, sent
