"""The wire contract: keys, envelope, every message type round trips bit for bit, and the
sequence tracker finds every gap and duplicate."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

from services import wire
from services.seqtrack import SeqTracker
from services.wire import models, proto
from services.wire.envelope import Envelope, EnvelopeError
from solver.states import RunState


def test_keys_round_trip():
    for stream, part, text in (("probes", None, "slosh/j-1/probes"), ("particles", 3, "slosh/j-1/particles/3"),
                               ("particles_info", 0, "slosh/j-1/particles/0/info"), ("log", "solver", "slosh/j-1/log/solver"),
                               ("control", None, "slosh/j-1/control"), ("meta", None, "slosh/j-1/meta")):
        assert wire.key("j-1", stream, part) == text
        pk = wire.parse(text)
        assert (pk.job, pk.stream) == ("j-1", stream) and pk.part == (None if part is None else str(part))
    for bad in ("slosh/j/unknown", "other/j/probes", "slosh/j/particles/x", "slosh/j/log/A B", "slosh"):
        with pytest.raises(wire.UnknownKey):
            wire.parse(bad)
    for bad_job in ("", "a/b", "*", "-x", "x" * 200):
        with pytest.raises(ValueError):
            wire.key(bad_job, "probes")


def test_every_stream_has_a_schema():
    for name, st in wire.STREAMS.items():
        if name in ("impacts", "stats"):
            continue  # the analytics issue defines them
        schema, schema_encoding, data, encoding = wire.schema_for(name)
        assert schema == st.schema and data and encoding in ("json", "protobuf")


def test_envelope():
    e = Envelope(2**32 - 1, 3, -1, 123)
    assert Envelope.unpack(e.pack()) == e
    signed = Envelope.unpack(e.pack() + b"t" * 32)
    assert signed.tag == b"t" * 32 and signed.seq == e.seq
    for bad in (None, b"", b"x" * 34, e.pack()[:-1], e.pack() + b"t" * 31):
        with pytest.raises(EnvelopeError):
            Envelope.unpack(bad)
    with pytest.raises(EnvelopeError, match="sequence number 4294967296 beyond"):  # MCAP's sequence is 32-bit
        Envelope.unpack(Envelope(2**32, 3, -1, 123).pack())


def test_probe_and_motion_batches_bit_exact():
    rng = np.random.default_rng(1)
    step = np.arange(100, 356, 2, dtype=np.int64)
    t = step * 1.234567e-4
    p = rng.standard_normal((len(step), 40)) * 1e5
    p[3, 4] = np.nextafter(0.0, 1.0)
    d = proto.decode_probes(proto.encode_probes(7, 2, step, t, p))
    assert d["seq"] == 7 and d["epoch"] == 2 and d["first_step"] == 100
    assert np.array_equal(d["step"], step) and np.array_equal(d["time"], t) and np.array_equal(d["pressure"], p)
    m = rng.standard_normal((len(step), 6))
    dm = proto.decode_motion(proto.encode_motion(1, 0, step, t, m))
    assert np.array_equal(dm["dof"], m)
    with pytest.raises(ValueError, match="do not fit"):
        bad = proto.ProbeBatchMsg(seq=1, probes=3)
        bad.step.extend([1, 2])
        bad.time.extend([0.0, 1.0])
        bad.pressure.extend([1.0] * 5)
        proto.decode_probes(bad.SerializeToString())


def test_point_cloud():
    rng = np.random.default_rng(2)
    pos = rng.random((1000, 3))
    t, pts = proto.decode_points(proto.encode_points(12.5, pos, rng.random(1000), rng.random(1000)))
    assert t == 12.5 and len(pts) == 1000
    assert np.array_equal(pts["x"], pos[:, 0].astype(np.float32))


def test_json_messages_round_trip():
    st = models.Status(state=RunState.RUNNING, step=5, time=0.1, dt=1e-4, t_end=1.0, steps_per_s=10.0, eta_s=None,
                       particles=10, ranks=2, cpu_efficiency_us=7.0, max_mach=0.1, max_drho=0.01, volume_drift=0.0,
                       imbalance=1.0, last_checkpoint=None, epoch=0)
    assert models.Status.decode(st.encode()) == st
    c = models.Control(command="pause", by="gw")
    assert models.Control.decode(c.encode()) == c
    with pytest.raises(ValueError):
        models.Control.decode(b'{"command": "explode"}')
    with pytest.raises(ValueError):
        models.Control.decode(b"not json")


def test_seq_tracker_finds_gaps_and_duplicates():
    rng = random.Random(3)
    seqs = list(range(1000))
    lost = set(rng.sample(seqs, 30))
    order = [s for s in seqs if s not in lost]
    rng.shuffle(order)  # arbitrary reordering
    t = SeqTracker()
    for s in order + order[:50]:
        t.add(s)
    assert t.duplicates == 50 and t.count == 1000 - 30
    missing = {s for a, b in t.missing() for s in range(a, b + 1)}
    assert missing == {s for s in lost if s < max(order)}
    t2 = SeqTracker.from_state(t.state())
    assert t2.missing() == t.missing()
    for a, b in t.missing():
        t.abandon(a, b)
    assert t.missing() == [] and t.watermark == max(order)
    late = min(lost)
    assert t.add(late) and t.count == 1000 - 29  # a late arrival after giving up is kept, not a duplicate
    assert len(t.above) == 0


def test_seq_tracker_memory_does_not_follow_the_sequence_number():
    """One message numbered 2,000,000 and giving up on the gap before it: a few entries,
    not two million (the recorder grew by 188 MB on that before)."""
    t = SeqTracker()
    for s in range(10):
        t.add(s)
    t.add(2_000_000)
    assert t.missing() == [(10, 1_999_999)]
    t.abandon(10, 1_999_999)
    assert t.watermark == 2_000_000 and t.missing() == [] and len(t.above) == 0
    st = t.state()
    assert len(json.dumps(st)) < 300, st
    assert t.add(500_000) and t.count == 12  # late, after giving up: recorded once
    assert not t.add(500_000) and t.duplicates == 1
    assert SeqTracker.from_state(t.state()).state() == t.state()
    old = {"watermark": 5, "above": [3, 4, 5, 8], "count": 4, "duplicates": 0, "first": 0, "last": 8,
           "abandoned": [3, 4, 5]}  # an index written before the ranges
    t3 = SeqTracker.from_state(old)
    assert t3.abandoned == [[3, 5]] and t3.missing() == [(6, 7)] and t3.add(4) and not t3.add(4)
