"""Checkpoints: the complete state of a run, written atomically, verified on load.

A checkpoint holds the particle arrays in storage order plus the positions of the last
neighbour-list rebuild, so a resumed run rebuilds the very same Verlet lists (same pair
order, same round-off) and continues bit for bit. Files are ``checkpoints/ckpt_<step>.h5``,
written to a temporary name, flushed, fsynced and renamed; each carries a format version
and a SHA-256 of its datasets. The last ``keep`` are kept.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

FORMAT = 1
ARRAYS = ("pos", "vel", "vol", "mass", "gid", "ref")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and the reason."""


@dataclass
class Checkpoint:
    step: int
    time: float
    epoch: int
    arrays: dict  # ARRAYS -> np.ndarray
    runner: dict  # loop state: umax, maxima, counters, next snapshot (JSON-able)
    case: dict  # the resolved case the run was started with
    path: Path | None = None
    inputs: dict | None = None  # Case.input_digests() at the run's start; None in checkpoints made before them


def _digest(arrays: dict, scalars: dict) -> str:
    h = hashlib.sha256()
    for name in ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    h.update(json.dumps(scalars, sort_keys=True).encode())
    return h.hexdigest()


def write(directory: Path, ck: Checkpoint, keep: int = 3) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"ckpt_{ck.step:010d}.h5"
    tmp = directory / f".ckpt_{ck.step:010d}.h5.tmp"
    scalars = {"step": ck.step, "time": ck.time, "epoch": ck.epoch, "runner": ck.runner, "case": ck.case}
    if ck.inputs is not None:
        scalars["inputs"] = ck.inputs
    with h5py.File(tmp, "w") as f:
        for name in ARRAYS:
            f.create_dataset(name, data=ck.arrays[name])
        f.attrs["format"] = FORMAT
        f.attrs["scalars"] = json.dumps(scalars, sort_keys=True)
        f.attrs["sha256"] = _digest(ck.arrays, scalars)
        f.flush()
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(directory)
    for old in sorted(directory.glob("ckpt_*.h5"))[:-keep]:
        old.unlink()
    return path


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def read(path: Path) -> Checkpoint:
    """Load and verify one checkpoint; raise CheckpointError saying what is wrong."""
    try:
        with h5py.File(path, "r") as f:
            fmt = int(f.attrs.get("format", -1))
            if fmt != FORMAT:
                raise CheckpointError(f"{path.name}: format {fmt}, this code reads format {FORMAT}")
            scalars = json.loads(f.attrs["scalars"])
            arrays = {name: f[name][()] for name in ARRAYS}
            digest = f.attrs["sha256"]
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError) as err:
        raise CheckpointError(f"{path.name}: unreadable or truncated ({err})") from None
    if _digest(arrays, scalars) != digest:
        raise CheckpointError(f"{path.name}: checksum mismatch (corrupt)")
    return Checkpoint(scalars["step"], scalars["time"], scalars["epoch"], arrays, scalars["runner"], scalars["case"], path,
                      scalars.get("inputs"))


def newest_valid(directory: Path, log=print) -> Checkpoint:
    """The newest checkpoint that verifies, falling back past corrupt ones (each reported)."""
    files = sorted(directory.glob("ckpt_*.h5"), reverse=True)
    if not files:
        raise CheckpointError(f"{directory}: no checkpoint to resume from")
    for p in files:
        try:
            return read(p)
        except CheckpointError as err:
            log(f"warning: skipping checkpoint {err}")
    raise CheckpointError(f"{directory}: every checkpoint is corrupt ({len(files)} tried)")
