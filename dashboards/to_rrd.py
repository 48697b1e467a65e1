"""``slosh mcap to-rrd FILES --out F.rrd``: the bridge's entities straight from a recording,
for viewing with no service running. Impacts come from the recording when the analytics
service was running; otherwise the POT engine is run over the recording's probes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import rerun as rr

from dashboards.blueprint import APP_ID
from dashboards.bridge import Bridge, BridgeOptions, batcher
from services.analytics.core import Settings
from services.analytics.offline import analyse
from services.mcapio import FILL_EPOCH, iter_recording, read_meta, segments


def mcap_to_rrd(files: list[Path], out: Path, opts: BridgeOptions | None = None) -> dict:
    files = segments(files)
    meta = read_meta(files)
    opts = dataclasses.replace(opts or BridgeOptions(max_points=0), flush_s=None)  # a file: chunks by rows
    rec = rr.RecordingStream(APP_ID, recording_id=meta.job, batcher_config=batcher(opts))
    rec.save(str(out))
    b = Bridge(rec, opts)
    b.on_meta(meta)
    recorded_impacts = False
    for r in iter_recording(files):
        if r.epoch == FILL_EPOCH or r.stream == "meta":
            continue
        recorded_impacts |= r.stream == "impacts"
        b.handle(r.stream, r.data, r.seq)
    if not recorded_impacts:
        job = analyse(files, Settings())
        for seq, imp in enumerate(job.impacts):
            b.handle("impacts", job.impact_msg(imp, seq).encode())
        b.handle("stats", job.stats_msg(meta.job, job.rows(bootstrap=0), final=True).encode())
    b.close()
    rec.flush()
    rec.disconnect()
    return b.counts
