"""Sequence bookkeeping per stream: what arrived, what is missing, what came twice.

Memory is O(out-of-order window + number of gaps), never O(a sequence number): everything
up to ``watermark`` has arrived or was given up; only sequence numbers received above it
are kept individually, and the ranges given up on (``abandoned``) as intervals. So one
message numbered 2,000,000 costs one entry, and giving up on the gap before it another.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field


@dataclass
class SeqTracker:
    watermark: int = -1  # every seq <= watermark has been seen or abandoned
    above: set[int] = field(default_factory=set)
    count: int = 0
    duplicates: int = 0
    first: int | None = None
    last: int | None = None
    abandoned: list[list[int]] = field(default_factory=list)  # sorted disjoint [lo, hi]: reported lost

    def _abandoned_at(self, seq: int) -> int:
        """Index of the abandoned interval holding ``seq``, or -1."""
        i = bisect.bisect_right(self.abandoned, [seq, float("inf")]) - 1
        return i if i >= 0 and self.abandoned[i][0] <= seq <= self.abandoned[i][1] else -1

    def add(self, seq: int) -> bool:
        """Record ``seq``; False if it was seen before (a duplicate)."""
        i = self._abandoned_at(seq)
        if i >= 0:  # a gap we had given up on, recovered after all
            lo, hi = self.abandoned.pop(i)
            self.abandoned[i:i] = [r for r in ([lo, seq - 1], [seq + 1, hi]) if r[0] <= r[1]]
            self.count += 1
            return True
        if seq <= self.watermark or seq in self.above:
            self.duplicates += 1
            return False
        self.count += 1
        self.first = seq if self.first is None else min(self.first, seq)
        self.last = seq if self.last is None else max(self.last, seq)
        self.above.add(seq)
        self._advance()
        return True

    def _advance(self) -> None:
        while True:
            nxt = self.watermark + 1
            if nxt in self.above:
                self.above.remove(nxt)
                self.watermark = nxt
                continue
            i = self._abandoned_at(nxt)
            if i < 0:
                return
            self.watermark = self.abandoned[i][1]

    def missing(self) -> list[tuple[int, int]]:
        """Inclusive ranges of seqs not seen (nor abandoned) below the highest one seen."""
        marks = sorted([(s, s) for s in self.above] + [(lo, hi) for lo, hi in self.abandoned if hi > self.watermark])
        out, lo = [], self.watermark + 1
        for a, b in marks:
            if a > lo:
                out.append((lo, a - 1))
            lo = max(lo, b + 1)
        return out

    def abandon(self, lo: int, hi: int) -> None:
        """Give up on ``lo..hi`` (reported as lost): move the watermark past them. The range
        stays listed, so that a late arrival is recorded, not taken for a duplicate."""
        lo = max(lo, 0)
        if hi < lo:
            return
        merged = []
        for a, b in sorted(self.abandoned + [[lo, hi]]):
            if merged and a <= merged[-1][1] + 1:
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        self.abandoned = merged
        self._advance()

    def state(self) -> dict:
        return {"watermark": self.watermark, "above": sorted(self.above), "count": self.count,
                "duplicates": self.duplicates, "first": self.first, "last": self.last,
                "abandoned_ranges": [list(r) for r in self.abandoned]}

    @classmethod
    def from_state(cls, d: dict) -> "SeqTracker":
        t = cls(d["watermark"], set(d["above"]), d["count"], d["duplicates"], d["first"], d["last"],
                [list(r) for r in d.get("abandoned_ranges", [])])
        for s in sorted(d.get("abandoned", ())):  # indexes written before the ranges: one number each
            if t.abandoned and t.abandoned[-1][1] + 1 == s:
                t.abandoned[-1][1] = s
            else:
                t.abandoned.append([s, s])
        t.above -= {s for lo, hi in t.abandoned for s in t.above if lo <= s <= hi}
        return t
