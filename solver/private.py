"""Data directories other local users may not read: jobs.sqlite, API tokens, run directories,
checkpoints and recordings live under them."""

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
