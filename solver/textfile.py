"""Input files read as text (case files, motion and RAO tables, probe layouts): a binary or
non-UTF-8 file is refused with a message naming the field that points at it, never a
UnicodeDecodeError traceback."""

from __future__ import annotations

from pathlib import Path


def read_text(path: Path, field: str, error: type[Exception] = ValueError) -> str:
    """The UTF-8 text of ``path``; ``error`` naming ``field`` when it is binary or not UTF-8."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise error(f"{field}: cannot read {path} ({err.strerror or err})") from None
    if b"\x00" in data:
        raise error(f"{field}: {path.name} is a binary file, not UTF-8 text")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise error(f"{field}: {path.name} is not UTF-8 text (byte {err.start} is 0x{data[err.start]:02x})") from None
