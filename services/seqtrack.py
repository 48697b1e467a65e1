"""Sequence bookkeeping per stream: what arrived, what is missing, what came twice.

Memory is O(out-of-order window), not O(run length): everything up to ``watermark`` has
arrived; only sequence numbers above it are kept individually.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class SeqTracker:
    watermark: int = -1  # every seq <= watermark has been seen
    above: set[int] = field(default_factory=set)
    count: int = 0
    duplicates: int = 0
    first: int | None = None
    last: int | None = None
    abandoned: set[int] = field(default_factory=set)  # reported lost: not waited for any more

    def add(self, seq: int) -> bool:
        """Record ``seq``; False if it was seen before (a duplicate)."""
        if seq <= self.watermark or seq in self.above:
            if seq not in self.abandoned:
                self.duplicates += 1
                return False
            self.abandoned.discard(seq)  # a gap we had given up on, recovered after all
            self.count += 1
            return True
        self.count += 1
        self.first = seq if self.first is None else min(self.first, seq)
        self.last = seq if self.last is None else max(self.last, seq)
        if seq == self.watermark + 1:
            self.watermark = seq
            while self.watermark + 1 in self.above:
                self.above.remove(self.watermark + 1)
                self.watermark += 1
        else:
            self.above.add(seq)
        return True

    def missing(self) -> list[tuple[int, int]]:
        """Inclusive ranges of seqs not seen below the highest one seen."""
        out, lo = [], self.watermark + 1
        for s in sorted(self.above):
            if s > lo:
                out.append((lo, s - 1))
            lo = s + 1
        return out

    def abandon(self, lo: int, hi: int) -> None:
        """Give up on ``lo..hi`` (reported as lost): move the watermark past them."""
        for s in range(lo, hi + 1):
            self.abandoned.add(s)
            self.above.add(s)
        while self.watermark + 1 in self.above:
            self.above.remove(self.watermark + 1)
            self.watermark += 1
        # abandoned seqs stay listed so that a late arrival is recorded, not taken for a duplicate

    def state(self) -> dict:
        return {"watermark": self.watermark, "above": sorted(self.above), "count": self.count,
                "duplicates": self.duplicates, "first": self.first, "last": self.last,
                "abandoned": sorted(self.abandoned)}

    @classmethod
    def from_state(cls, d: dict) -> "SeqTracker":
        return cls(d["watermark"], set(d["above"]), d["count"], d["duplicates"], d["first"], d["last"],
                   set(d.get("abandoned", ())))
