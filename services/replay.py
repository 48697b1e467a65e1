"""``slosh replay``: a recording back onto Zenoh, with its original timing scaled or as
fast as the consumers take it, so analytics and the viewer work on it as on a live run.

Messages go out in recording order with their recorded sequence numbers and epochs (the
envelope), on the keys of ``--job`` (default: the recorded job), all at one priority so
that Zenoh keeps that order end to end. The meta is answered to
late joiners by a queryable. Samples filled from ``probes.h5`` are not replayed (they
were never live); ``slosh mcap export`` includes them. Only the solver's streams are
replayed, signed with the key of ``--job`` (``services.signing.solver_key``) under the
``solver`` identity: the recorded impacts, statistics and service logs are the analytics'
and the recorder's to publish, and the analytics derives them again from the replay.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from services import signing, wire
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
    job_key: bytes | None = None  # None: signing.solver_key(job)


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
    sent = skipped = not_solver = 0
    key = cfg.job_key if cfg.job_key is not None else signing.solver_key(job)
    with open_session(cfg.connect, cfg.creds) as s:
        pubs: dict[str, zenoh.Publisher] = {}
        mk = wire.key(job, "meta")
        meta_env = signing.attach(key, mk, Envelope.now(0, meta.epoch).pack(), meta_bytes)
        q = s.declare_queryable(mk, lambda query: query.reply(mk, meta_bytes, attachment=meta_env))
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
            if not signing.signed_stream(wire.parse(topic)):
                not_solver += 1
                continue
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
            pub.put(data, attachment=signing.attach(key, topic, env.pack(), data))
            sent += 1
        time.sleep(cfg.linger)
        q.undeclare()
        for p in pubs.values():
            p.undeclare()
    print(f"replayed {sent} messages of {len(files)} segment(s) as job {job}"
          + (f" ({skipped} filled samples not replayed)" if skipped else "")
          + (f" ({not_solver} messages of the services not replayed: the analytics derives them again)"
             if not_solver else ""), file=sys.stderr)
    return 0
