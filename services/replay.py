"""``slosh replay``: a recording back onto Zenoh, with its original timing scaled or as
fast as the consumers take it, so analytics and the viewer work on it as on a live run.

Messages go out in recording order with their recorded sequence numbers and epochs (the
envelope), on the keys of ``--job`` (default: the recorded job), all at one priority so
that Zenoh keeps that order end to end. The meta is answered to
late joiners by a queryable. Samples filled from ``probes.h5`` are not replayed (they
were never live); ``slosh mcap export`` includes them.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from services import wire
from services.mcapio import FILL_EPOCH, iter_recording, read_meta, segments
from services.wire import proto
from services.wire.envelope import Envelope
from services.zsession import Credentials, open_session


@dataclass
class ReplayConfig:
    files: list[Path]
    speed: float | None = 1.0  # None: as fast as possible
    job: str | None = None
    connect: list[str] | None = None
    creds: Credentials | None = None
    linger: float = 1.0  # [s] the meta queryable stays this long after the last message


def _step(stream: str, data: bytes, info_steps: dict[int, int], seq: int) -> int:
    if stream == "probes":
        return int(proto.ProbeBatchMsg.FromString(data).first_step)
    if stream == "motion":
        return int(proto.MotionBatchMsg.FromString(data).first_step)
    if stream in ("status", "particles_info"):
        s = json.loads(data)["step"]
        if stream == "particles_info":
            info_steps[seq] = s
        return int(s)
    if stream == "particles":
        return info_steps.pop(seq, -1)
    return -1


def main(cfg: ReplayConfig, stop: threading.Event | None = None, ready=None) -> int:
    files = segments(cfg.files)
    meta = read_meta(files)
    job = wire.keys.check_job(cfg.job or meta.job)
    meta_bytes = meta.model_copy(update={"job": job}).encode()
    stop = stop or threading.Event()
    info_steps: dict[int, int] = {}
    sent = skipped = 0
    with open_session(cfg.connect, cfg.creds) as s:
        pubs: dict[str, zenoh.Publisher] = {}
        meta_env = Envelope.now(0, meta.epoch).pack()
        q = s.declare_queryable(wire.key(job, "meta"), lambda query: query.reply(wire.key(job, "meta"), meta_bytes,
                                                                                  attachment=meta_env))
        if ready is not None:
            ready()
        t0_rec = t0 = None
        metas_sent: set[int] = set()
        for rec in iter_recording(files):
            if stop.is_set():
                break
            if rec.epoch == FILL_EPOCH:
                skipped += 1
                continue
            topic = rec.topic.split("/", 2)
            topic = f"{topic[0]}/{job}/{topic[2]}"
            data = rec.data
            if rec.stream == "meta":
                if rec.epoch in metas_sent:
                    continue  # each segment repeats the meta
                metas_sent.add(rec.epoch)
                data = wire.models.Meta.decode(data).model_copy(update={"job": job}).encode()
            if cfg.speed is not None:
                if t0_rec is None:
                    t0_rec, t0 = rec.log_time, time.monotonic()
                delay = t0 + (rec.log_time - t0_rec) / 1e9 / cfg.speed - time.monotonic()
                if delay > 0:
                    stop.wait(delay)
            pub = pubs.get(topic)
            if pub is None:
                pub = pubs[topic] = s.declare_publisher(
                    topic, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE,
                    priority=zenoh.Priority.DATA)
            env = Envelope.now(rec.seq, rec.epoch, _step(rec.stream, rec.data, info_steps, rec.seq))
            pub.put(data, attachment=env.pack())
            sent += 1
        time.sleep(cfg.linger)
        q.undeclare()
        for p in pubs.values():
            p.undeclare()
    print(f"replayed {sent} messages of {len(files)} segment(s) as job {job}"
          + (f" ({skipped} filled samples not replayed)" if skipped else ""), file=sys.stderr)
    return 0
