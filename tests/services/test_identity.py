"""Only a job's own solver can put that job's data: the attack of the report (a solver
identity writing another job's probes a few batches ahead, a forged meta naming a
directory) over a real router, recorder and analytics. The fakes are refused and logged,
the recording is complete and equals probes.h5, the live impacts equal ``slosh pot``'s;
and a duplicate sequence number with different content is reported, not resolved."""

from __future__ import annotations

import json
import time

import h5py
import numpy as np
import zenoh

from services import signing
from services.wire import models, proto
from services.wire.envelope import Envelope
from services.zsession import open_session
from tests.services.test_analytics import N_STEPS, offline, stored, stream, wait_final


def fake_batch(seq: int, step0: int, width: int) -> bytes:
    step = np.arange(step0, step0 + 5 * 64, 5, dtype=np.int64)
    return proto.encode_probes(seq, 0, step, step * 1e-4, np.full((len(step), width), 9e6))


def test_spoofed_job_data_is_refused_and_nothing_is_lost(stack, tmp_path):
    rec = tmp_path / "rec"
    recorder = stack.recorder(rec)
    ana = stack.start("service", "analytics", "--out", str(tmp_path / "ana"), "--connect", stack.endpoint,
                      name="analytics")
    ana.wait_for("listening on")
    evil = tmp_path / "evil"  # a directory the attacker would like the analytics to write into
    evil.mkdir()
    with h5py.File(evil / "probes.h5", "w"):
        pass
    out = tmp_path / "run"
    meta = json.loads(_real_meta(out))
    forged_meta = models.Meta.model_validate({**meta, "out_dir": str(evil)}).encode()
    attacker_key = stack.job_key("attacker")  # a solver's identity and key, for its own job
    right_key = stack.job_key("victim")
    width = len(meta["probes"])
    with open_session([stack.endpoint], stack.creds("solver")) as session:
        time.sleep(0.5)
        s = _Blocking(session)
        for seq in (3, 4, 5):  # a few batches ahead, as in the report
            body = fake_batch(seq, 64 * 5 * seq, width)
            env = Envelope.now(seq, 0, 64 * 5 * seq).pack()
            s.put("slosh/victim/probes", body, attachment=signing.attach(attacker_key, "slosh/victim/probes", env, body))
        body = fake_batch(6, 64 * 5 * 6, width)
        s.put("slosh/victim/probes", body, attachment=Envelope.now(6, 0).pack())  # unsigned
        altered = signing.attach(right_key, "slosh/victim/probes", Envelope.now(7, 0).pack(), body)
        s.put("slosh/victim/probes", fake_batch(7, 64 * 5 * 7, width), attachment=altered)  # the tag of other bytes
        meta_att = signing.attach(attacker_key, "slosh/victim/meta", Envelope.now(0, 0).pack(), forged_meta)
        s.put("slosh/victim/meta", forged_meta, attachment=meta_att)
        # and it answers the analytics' query for the job's meta, next to the real solver
        q = session.declare_queryable("slosh/victim/meta",
                                lambda query: query.reply("slosh/victim/meta", forged_meta, attachment=meta_att))
        time.sleep(1.0)
        stream(stack, out, "victim", steps_per_s=20_000)
        final = wait_final(tmp_path / "ana" / "victim" / "stats.json")
        q.undeclare()
    time.sleep(3.0)  # the recorder closes the job's segment after its final status
    for proc in (recorder, ana):
        assert "REFUSED slosh/victim/probes epoch 0 seq 3: bad signature" in proc.text(), proc.text()
        assert "REFUSED slosh/victim/meta" in proc.text(), proc.text()
    assert not (evil / "analytics").exists()
    v = stack.run("mcap", "verify", str(rec / "victim"), "--against", str(out / "probes.h5"))
    assert v.returncode == 0 and "every sample exactly once" in v.stdout, v.stdout + v.stderr
    _job, ref = offline(out)
    assert final["impacts"] == len(ref) and stored(tmp_path / "ana" / "victim" / "impacts.sqlite") == ref
    assert all(r[2] < 9e6 for r in ref)


class _Blocking:
    """Puts that wait rather than drop under congestion: each fake must reach the services."""

    def __init__(self, session):
        self.session = session

    def put(self, key, body, attachment):
        self.session.put(key, body, attachment=attachment, congestion_control=zenoh.CongestionControl.BLOCK)


def _real_meta(out, job: str = "victim") -> bytes:
    from services.publisher import StreamOptions, meta_message
    from tests.services import synthetic

    return meta_message(synthetic.meta(), job, StreamOptions(job=job, out_dir=str(out))).encode()


def test_duplicate_with_other_content_is_reported(stack, tmp_path):
    """Two publishers of one job (the job's key, the same epoch) send different batches under
    one number: the recorder keeps the first, saves the second beside it, logs a CONFLICT,
    and verify fails on it."""
    rec = tmp_path / "rec"
    recorder = stack.recorder(rec)
    key = stack.job_key("dup")
    k = "slosh/dup/probes"
    meta = _real_meta(tmp_path / "run", "dup")
    width = len(json.loads(meta)["probes"])
    with open_session([stack.endpoint], stack.creds("solver")) as s:
        time.sleep(0.5)
        s.put("slosh/dup/meta", meta, attachment=signing.attach(key, "slosh/dup/meta", Envelope.now(0, 0).pack(), meta),
              congestion_control=zenoh.CongestionControl.BLOCK)
        for seq, fill in ((0, 1.0), (1, 2.0), (1, 3.0), (1, 2.0), (2, 4.0)):
            body = proto.encode_probes(seq, 0, np.array([seq * 10]), np.array([seq * 1e-3]), np.full((1, width), fill))
            s.put(k, body, attachment=signing.attach(key, k, Envelope.now(seq, 0, seq * 10).pack(), body),
                  congestion_control=zenoh.CongestionControl.BLOCK)
            time.sleep(0.05)
        time.sleep(1.0)
    text = recorder.text()
    assert "CONFLICT slosh/dup/probes epoch 0 seq 1: arrived twice with different content" in text, text
    assert text.count("CONFLICT") == 1  # the exact copy that came third is a plain duplicate
    kept = list((rec / "dup" / "conflicts").iterdir())
    assert len(kept) == 1 and proto.decode_probes(kept[0].read_bytes())["pressure"][0, 0] == 3.0
    recorder.stop()
    v = stack.run("mcap", "verify", str(rec / "dup"))
    assert v.returncode != 0 and "CONFLICT: slosh/dup/probes epoch 0 seq 1" in v.stdout, v.stdout + v.stderr
