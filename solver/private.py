"""Data directories and secret files other local users may not read: jobs.sqlite, API tokens,
run directories, checkpoints and recordings live under the directories; keys, passwords and
tokens are the files."""

from __future__ import annotations

import os
from pathlib import Path


def private_dir(path: Path) -> Path:
    """``path``, created if need be, made owner-only (0700): what is under it, whatever its own
    mode, is out of other users' reach."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    return path


def write_private(path: Path, text: str, *, exclusive: bool = False) -> None:
    """Write ``text`` to a file only its owner may read or write (0600, also when the file was
    there with a wider mode). ``exclusive``: FileExistsError when it exists (never overwrite)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | (os.O_EXCL if exclusive else os.O_TRUNC), 0o600)
    os.fchmod(fd, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
