"""The envelope every message carries as its Zenoh attachment (and, in MCAP, as the
message's ``sequence``, ``publish_time`` and the channel's ``epoch`` metadata).

``seq`` counts the messages of one stream of one publisher within one restart epoch,
from 0 without holes: a consumer that sees a jump knows what it missed.

A solver's messages carry 32 more bytes after the envelope: the job's HMAC tag
(``services.signing``; wire 1.3). ``seq`` is below 2**32 (MCAP's message sequence).
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass

from services.wire.keys import WIRE_VERSION

_FMT = struct.Struct("<4sBBQIqq")
MAGIC = b"SLSH"
SIZE = _FMT.size
TAG_SIZE = 32
MAX_SEQ = 2**32 - 1
#: the largest Zenoh message any router or client of the system takes in
#: (``transport/link/rx/max_message_size``; Zenoh's default is 1 GiB): a larger one is dropped
#: at the first hop. It holds a probe batch of ``models.MAX_PROBES`` probes (256 steps of 8-byte
#: pressures, 205 MB); the publisher decimates a snapshot that would not fit.
MAX_MESSAGE_BYTES = 256 * 2**20


class EnvelopeError(ValueError):
    pass


@dataclass(frozen=True)
class Envelope:
    seq: int
    epoch: int
    step: int  # the (first) solver step the message is about, -1 when none
    pub_ns: int  # wall clock at publication [ns since the Unix epoch]
    tag: bytes = b""  # the job's HMAC tag of a solver message (services.signing), not part of pack()

    def pack(self) -> bytes:
        return _FMT.pack(MAGIC, WIRE_VERSION[0], WIRE_VERSION[1], self.seq, self.epoch, self.step, self.pub_ns)

    @classmethod
    def unpack(cls, data: bytes | None) -> "Envelope":
        if data is None or len(data) not in (SIZE, SIZE + TAG_SIZE):
            raise EnvelopeError(f"missing or malformed envelope ({0 if data is None else len(data)} bytes)")
        magic, major, _minor, seq, epoch, step, pub_ns = _FMT.unpack(data[:SIZE])
        if magic != MAGIC:
            raise EnvelopeError("envelope magic is not SLSH")
        if major != WIRE_VERSION[0]:
            raise EnvelopeError(f"wire version {major}.x is not {WIRE_VERSION[0]}.x")
        if seq > MAX_SEQ:
            raise EnvelopeError(f"sequence number {seq} beyond {MAX_SEQ}")
        return cls(seq, epoch, step, pub_ns, bytes(data[SIZE:]))

    @classmethod
    def now(cls, seq: int, epoch: int, step: int = -1) -> "Envelope":
        return cls(seq, epoch, step, time.time_ns())
