"""Types for the CLI's numeric options that refuse, at parse time, what would hurt later: NaN,
infinities (``inf``, ``1e309``), and values out of range (argparse exits 2 with
``argument --NAME: ...``). Every int or float option of ``slosh`` takes one of these
(``tests/solver/test_case_input.py`` walks the parser to check it)."""

from __future__ import annotations

import argparse
import math
import re


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False, above: bool = False):
    """A parser of one number in [lo, hi] (``above``: lo itself excluded); an integer with ``integer``."""
    kind = "an integer" if integer else "a finite number"

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}")
        if lo is not None and (value <= lo if above else value < lo):
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {'>' if above else '>='} {lo:g}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be <= {hi:g}")
        return value

    parse.__name__ = "integer" if integer else "number"
    parse.bounds = (lo, hi, above)  # what a test needs to find an out-of-range value
    return parse


#: a count of things (threads, ranks, steps, particles): at least 1
count = number(1, integer=True)
#: a count that may be 0 (0 often meaning "all" or "none")
count0 = number(0, integer=True)
#: a TCP port
port = number(1, 65535, integer=True)
#: a duration, a rate or a scale [> 0]
positive = number(0.0, above=True)
#: a duration or a window that may be 0
non_negative = number(0.0)


def size(text: str) -> int:
    """A size in bytes from ``512MiB``, ``1GiB``, ``64G`` or a bare number of bytes."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([KMGT]i?B?)?", text.strip(), re.I)
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r}: a size like 512MiB or 1GiB")
    unit = (m[2] or "").upper()[:1]
    return int(float(m[1]) * {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}[unit])
