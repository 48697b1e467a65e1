"""The bridge: decoded stream messages in, Rerun entities out. The same object serves the
live Zenoh subscription, ``slosh replay`` streams, and ``slosh mcap to-rrd``."""

from __future__ import annotations

import collections
from dataclasses import dataclass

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

    def on_meta(self, meta: models.Meta) -> None:
        if self.meta is not None and self.meta.case_hash == meta.case_hash:
            return
        self.meta = meta
        self.critical = entities.critical_probes(meta)
        self.impacts = entities.ImpactView(meta)
        self.rec.send_blueprint(blueprint(self.critical))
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
            entities.log_probes(rec, m, proto.decode_probes(payload), self.critical)
            self.counts["probes"] += 1
        elif stream == "motion":
            entities.log_motion(rec, m, proto.decode_motion(payload), self.opts.motion_every)
            self.counts["motion"] += 1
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
            entities.log_stats(rec, m, models.StatsMsg.decode(payload))
            self.counts["stats"] += 1
        elif stream == "status":
            entities.log_status(rec, m, models.Status.decode(payload))
            self.counts["status"] += 1
