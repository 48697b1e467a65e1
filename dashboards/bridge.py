"""The bridge: decoded stream messages in, Rerun entities out. The same object serves the
live Zenoh subscription, ``slosh replay`` streams, and ``slosh mcap to-rrd``."""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass

import numpy as np
import rerun as rr

from dashboards import entities
from dashboards.blueprint import blueprint
from services.wire import models, proto


EARLY_LIMIT = 20_000  # messages kept while waiting for a job's meta


@dataclass
class BridgeOptions:
    max_points: int = 200_000  # particles per snapshot in the live view
    vmax_bar: float = 10.0  # top of the pressure colour scale [bar, ship scale]
    motion_every: int = 10  # motion samples logged: every k-th
    #: probe and motion samples are sent to Rerun in chunks of up to ``chunk_rows`` rows (the
    #: viewer compacts to 4096-row chunks anyway), and at least every ``flush_s`` seconds of
    #: wall time live (None: only by rows, for files written offline); the static tables
    #: (impact history, headline) are re-logged at most that often too
    chunk_rows: int = 4096
    flush_s: float | None = 1.0
    #: the headline table is re-logged when the impact count changed or the statistics are
    #: final, else at most this often [s of wall time]
    table_every_s: float = 10.0


def batcher(opts: BridgeOptions) -> rr.ChunkBatcherConfig:
    """The SDK batches what ``rec.log`` sends into chunks per entity: about one per ``flush_s``
    live (not one per message), large ones offline."""
    if opts.flush_s is None:
        return rr.ChunkBatcherConfig(flush_tick=10.0, flush_num_bytes=8 << 20, flush_num_rows=opts.chunk_rows)
    return rr.ChunkBatcherConfig(flush_tick=opts.flush_s, flush_num_bytes=1 << 20, flush_num_rows=opts.chunk_rows)


class _Columns:
    """Decoded column batches of one stream, sent as one chunk per entity when full or due."""

    def __init__(self):
        self.parts: list[dict] = []
        self.rows = 0

    def add(self, batch: dict) -> None:
        self.parts.append({k: v for k, v in batch.items() if isinstance(v, np.ndarray)})  # the columns
        self.rows += len(batch["step"])

    def take(self) -> dict | None:
        if not self.parts:
            return None
        out = {k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]}
        self.parts, self.rows = [], 0
        return out


class Bridge:
    """One job's recording stream: ``handle(stream, payload)`` for every message."""

    def __init__(self, rec: rr.RecordingStream, opts: BridgeOptions):
        self.rec, self.opts = rec, opts
        self.meta: models.Meta | None = None
        self.impacts: entities.ImpactView | None = None
        self.critical: list[str] = []
        self.counts = {"particles": 0, "points": 0, "probes": 0, "impacts": 0, "status": 0, "stats": 0, "motion": 0}
        self.info: dict[int, models.ParticlesInfo] = {}
        # what came before the meta (a viewer started mid-run backfills the impacts and stats of
        # the publishers' caches before its meta query is answered): placed once the meta is here
        self.early: collections.deque = collections.deque(maxlen=EARLY_LIMIT)
        self.pending = {"probes": _Columns(), "motion": _Columns()}
        self.last_flush = time.monotonic()
        self.table_shown: tuple[int, bool, float] | None = None  # (impacts, final, wall time) of the logged table
        self.unshown: models.StatsMsg | None = None  # the latest statistics whose table was not re-logged

    def on_meta(self, meta: models.Meta) -> None:
        if self.meta is not None and self.meta.case_hash == meta.case_hash:
            return
        if self.meta is not None:
            self.close()  # what is pending belongs to the job's previous case
        self.meta = meta
        self.critical = entities.critical_probes(meta)
        self.impacts = entities.ImpactView(meta)
        self.unshown, self.table_shown = None, None
        self.rec.send_blueprint(blueprint(meta, self.critical, self.opts.vmax_bar))
        entities.log_static(self.rec, meta, self.opts.vmax_bar)
        early, self.early = list(self.early), collections.deque(maxlen=EARLY_LIMIT)
        for item in early:
            self.handle(*item)

    def handle(self, stream: str, payload: bytes, seq: int = -1) -> None:
        if stream == "meta":
            self.on_meta(models.Meta.decode(payload))
            return
        if self.meta is None:  # nothing can be placed before the meta (the caller asks for it)
            if stream != "particles":  # clouds are superseded anyway, and large
                self.early.append((stream, payload, seq))
            return
        m, rec = self.meta, self.rec
        if stream == "probes":
            self.pending["probes"].add(proto.decode_probes(payload))
            self.counts["probes"] += 1
            self.tick()
        elif stream == "motion":
            batch = proto.decode_motion(payload)
            entities.log_pose(rec, m, batch)
            self.pending["motion"].add(batch)
            self.counts["motion"] += 1
            self.tick()
        elif stream == "particles_info":
            i = models.ParticlesInfo.decode(payload)
            self.info[i.seq] = i
        elif stream == "particles":
            t, pts = proto.decode_points(payload)
            i = self.info.pop(seq, None)
            step = i.step if i is not None else int(round(t / m.dt))
            self.counts["points"] += entities.log_particles(rec, m, t, step, pts, self.opts.vmax_bar, self.opts.max_points)
            self.counts["particles"] += 1
            while len(self.info) > 64:  # infos whose cloud never came
                self.info.pop(next(iter(self.info)))
        elif stream == "impacts":
            self.impacts.log(rec, models.ImpactMsg.decode(payload))
            self.counts["impacts"] += 1
        elif stream == "stats":
            s = models.StatsMsg.decode(payload)
            now = time.monotonic()
            last = self.table_shown
            table = (last is None or s.final or s.impacts != last[0]
                     or now - last[2] >= self.opts.table_every_s) and not (last and last[1] and not s.final)
            entities.log_stats(rec, m, s, table=table)
            if table:
                self.table_shown, self.unshown = (s.impacts, s.final, now), None
            elif not last[1]:  # (after the final table, a late non-final one is not shown)
                self.unshown = s
            self.counts["stats"] += 1
        elif stream == "status":
            entities.log_status(rec, m, models.Status.decode(payload))
            self.counts["status"] += 1

    def tick(self) -> None:
        """Send what is due: buffered columns that fill a chunk, or everything pending once
        ``flush_s`` has passed (the viewer's loop calls this while the streams are quiet)."""
        due = self.opts.flush_s is not None and time.monotonic() - self.last_flush >= self.opts.flush_s
        if due or any(p.rows >= self.opts.chunk_rows for p in self.pending.values()):
            self.flush(all_streams=due)

    def flush(self, all_streams: bool = True) -> None:
        """Everything pending into the recording (the end of a file, the end of the viewer)."""
        if self.meta is None:
            return
        for stream, pend in self.pending.items():
            if not all_streams and pend.rows < self.opts.chunk_rows:
                continue
            batch = pend.take()
            if batch is None:
                continue
            if stream == "probes":
                entities.log_probes(self.rec, self.meta, batch, self.critical)
            else:
                entities.log_motion(self.rec, self.meta, batch, self.opts.motion_every)
        if all_streams:
            self.impacts.flush(self.rec)
            self.last_flush = time.monotonic()

    def close(self) -> None:
        """The end of the stream: everything pending, and the latest headline table."""
        self.flush()
        if self.unshown is not None and self.meta is not None:
            entities.log_stats(self.rec, self.meta, self.unshown)
            self.unshown = None
