"""Analytics latency: from the publication of the probe batch holding the sample that
closes an impact to the publication of that impact, at the full IW probe rate (40 probes
every step) at the reference 1,000 steps per second of wall time, synthetic impacts.

    python tests/bench/analytics_latency.py [--seconds 60] [--steps-per-s 1000]

Prints one JSON line: impacts (10 per wall second), p50/p99/max latency [ms], the service's peak RSS.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from services.publisher import StreamOptions, ZenohSink
from services.wire import models, proto
from services.wire.envelope import Envelope
from services.zsession import credentials, open_session
from tests.bench._stack import SLOSH, _wait, peak_rss_mb, router_and_recorder
from tests.services import synthetic


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--steps-per-s", type=float, default=1000.0)
    a = ap.parse_args()
    n_steps = int(a.seconds * a.steps_per_s)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with router_and_recorder(tmp, recorder=False) as (ep, _):
            log = tmp / "analytics.log"
            ana = subprocess.Popen([SLOSH, "service", "analytics", "--out", str(tmp / "ana"), "--connect", ep],
                                   stdout=open(log, "w"), stderr=subprocess.STDOUT)
            _wait(log, "listening on", ana)
            batches: list[tuple[int, int, int]] = []  # (first step, last step, pub_ns)
            impacts: list[tuple[int, int]] = []  # (closed step, pub_ns)
            lock = threading.Lock()

            def on_probe(s):
                env = Envelope.unpack(s.attachment.to_bytes())
                d = proto.decode_probes(s.payload.to_bytes())
                with lock:
                    batches.append((int(d["step"][0]), int(d["step"][-1]), env.pub_ns))

            def on_impact(s):
                env = Envelope.unpack(s.attachment.to_bytes())
                m = models.ImpactMsg.decode(s.payload.to_bytes())
                with lock:
                    impacts.append((m.closed_step, env.pub_ns))

            with open_session([ep], credentials("viewer")) as ses:
                subs = [ses.declare_subscriber("slosh/lat/probes", on_probe),
                        ses.declare_subscriber("slosh/lat/impacts", on_impact)]
                time.sleep(0.5)
                sink = ZenohSink(StreamOptions(job="lat", connect=[ep], creds=credentials("solver"), out_dir=""))
                sink.connect()
                synthetic.play([sink], n_steps, a.steps_per_s, n_impacts=int(a.seconds * 10))
                time.sleep(3.0)
                for s in subs:
                    s.undeclare()
            peak = peak_rss_mb(ana.pid)
            t_stop = time.monotonic()
            ana.send_signal(signal.SIGINT)
            try:
                ana.wait(60)
            except subprocess.TimeoutExpired:
                ana.kill()
                print(f"the service did not stop within 60 s of SIGINT:\n{log.read_text()[-2000:]}")
            stop_s = time.monotonic() - t_stop
    lat, where = [], []
    for closed, t_imp in impacts:
        b = next((b for b in batches if b[0] <= closed <= b[1]), None)
        if b is not None:
            lat.append((t_imp - b[2]) / 1e6)
            where.append(closed)
    lat = np.array(lat)
    worst = np.argsort(lat)[::-1][:5]
    print(json.dumps({"steps": n_steps, "steps_per_s": a.steps_per_s, "probes": 40, "probe_batches": len(batches),
                      "impacts": len(impacts), "matched": len(lat),
                      "latency_ms_p50": round(float(np.percentile(lat, 50)), 1) if len(lat) else None,
                      "latency_ms_p99": round(float(np.percentile(lat, 99)), 1) if len(lat) else None,
                      "latency_ms_max": round(float(lat.max()), 1) if len(lat) else None,
                      "analytics_peak_rss_MB": round(peak, 1), "stop_s": round(stop_s, 2),
                      "worst_ms_at_step": [(round(float(lat[i]), 1), int(where[i])) for i in worst]}))


if __name__ == "__main__":
    main()
