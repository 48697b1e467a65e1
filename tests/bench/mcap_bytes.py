"""MCAP bytes per simulated second of a streamed case (default the IW quick case), with the
case's own probe (every step) and snapshot settings, router and recorder running.

    python tests/bench/mcap_bytes.py [--case lng-iw-quick] [--ranks 1]

Prints one JSON line: recording bytes, simulated seconds (model and ship scale), bytes per
simulated second, and per stream.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import tempfile
import time
from pathlib import Path

from services.mcapio import iter_recording
from tests.bench._stack import SLOSH, router_and_recorder


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="lng-iw-quick")
    ap.add_argument("--ranks", type=int, default=1)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with router_and_recorder(tmp) as (ep, _rec):
            t0 = time.monotonic()
            subprocess.run([SLOSH, "run", a.case, "--out", str(tmp / "run"), "--quiet", "--ranks", str(a.ranks),
                            "--stream", "--job", "bytes", "--connect", ep], check=True, capture_output=True)
            wall = time.monotonic() - t0
            job = tmp / "rec" / "bytes"
            end = time.monotonic() + 60
            while time.monotonic() < end and json.loads((job / "index.json").read_text())["segments"][-1]["state"] != "closed":
                time.sleep(0.2)
        run = json.loads((tmp / "run" / "run.json").read_text())
        size = sum(p.stat().st_size for p in job.glob("*.mcap"))
        per_stream: dict[str, int] = {}
        for rec in iter_recording([job]):
            per_stream[rec.stream] = per_stream.get(rec.stream, 0) + len(rec.data)
        t = run["simulated_time_s"]
        lam = run["report_scale"]
        print(json.dumps({
            "case": a.case, "particles": run["particles"], "steps": run["steps"], "wall_s": round(wall, 1),
            "simulated_s_model": t, "simulated_s_ship": t * math.sqrt(lam), "mcap_bytes": size,
            "mcap_bytes_per_simulated_s_model": round(size / t), "mcap_bytes_per_simulated_s_ship": round(size / t / math.sqrt(lam)),
            "probes_h5_bytes": (tmp / "run" / "probes.h5").stat().st_size,
            "uncompressed_payload_bytes_per_stream": per_stream,
        }))


if __name__ == "__main__":
    main()
