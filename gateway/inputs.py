"""Files a job reads: a job cannot make the gateway read outside its own directories.

A case names files in three fields (``motion.path``, ``motion.rao_table``,
``probe_layout.path``). Through the gateway each must be one of
- a file uploaded with the job (``files`` in the request: name -> base64), stored in the
  job's ``inputs/`` and named by that bare name;
- a file under the gateway's shared inputs directory ``<data>/inputs/`` (an absolute path
  or ``inputs/NAME`` relative to it), put there by the operator;
- for a built-in case, the files that ship with it (relative to the package's cases).
Anything else (``/etc/passwd``, ``../jobs.sqlite``, a symlink out) is a 422 naming the field.
"""

from __future__ import annotations

import base64
import binascii
import re
from pathlib import Path

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
FILE_FIELDS = (("motion", "path"), ("motion", "rao_table"), ("probe_layout", "path"))
MAX_FILES = 16


def write_uploads(files: dict[str, str], inputs: Path) -> None:
    """Decode and store the uploaded files; ValueError names the bad one."""
    if len(files) > MAX_FILES:
        raise ValueError(f"files: at most {MAX_FILES} files per job")
    decoded = {}
    for name, text in files.items():
        if not NAME.fullmatch(name) or name in (".", ".."):
            raise ValueError(f"files.{name}: a file name is letters, digits, '.', '_' and '-' (no directories)")
        try:
            decoded[name] = base64.b64decode(text, validate=True)
        except (binascii.Error, ValueError):
            raise ValueError(f"files.{name}: not base64") from None
    inputs.mkdir(parents=True, exist_ok=True)
    for name, blob in decoded.items():
        (inputs / name).write_bytes(blob)


def confine_paths(data: dict, *, uploads: Path, shared: Path, base: Path | None) -> dict:
    """``data`` with every file field made absolute and checked to lie in an allowed place."""
    roots = [uploads.resolve(), shared.resolve()] + ([base.resolve()] if base is not None else [])
    out = dict(data)
    for table, key in FILE_FIELDS:
        sub = out.get(table)
        if not isinstance(sub, dict) or sub.get(key) is None:
            continue
        value = sub[key]
        if not isinstance(value, str):
            continue  # the case model reports the type
        p = Path(value)
        if p.is_absolute():
            cand = p
        elif len(p.parts) > 1 and p.parts[0] == "inputs":
            cand = shared.joinpath(*p.parts[1:])
        elif (uploads / p).exists() or base is None:
            cand = uploads / p
        else:
            cand = base / p
        real = cand.resolve()
        if not any(real.is_relative_to(r) for r in roots):
            raise ValueError(f"{table}.{key}: {value!r} is outside the job's uploaded files and the gateway's "
                             f"inputs directory (upload it with the job in 'files')")
        if not real.is_file():
            raise ValueError(f"{table}.{key}: no file {value!r} (upload it with the job in 'files', or put it in "
                             f"the gateway's inputs directory)")
        _no_outside_refs(real, f"{table}.{key}")
        out[table] = {**sub, key: str(real)}
    return out


def _no_outside_refs(path: Path, field: str) -> None:
    """An HDF5 file may point at other files (external links, external or virtual datasets);
    one named by a job may not, or reading it would read outside the allowed places."""
    with open(path, "rb") as f:
        if f.read(8) != b"\x89HDF\r\n\x1a\n":
            return
    import h5py

    bad: list[str] = []
    try:
        with h5py.File(path, "r") as h5:
            h5.visititems_links(lambda name, link: bad.append(name) if isinstance(link, h5py.ExternalLink) else None)
            if not bad:
                h5.visititems(lambda name, obj: bad.append(name) if isinstance(obj, h5py.Dataset)
                              and (obj.external or obj.is_virtual) else None)
    except OSError as err:
        raise ValueError(f"{field}: {path.name}: not a readable HDF5 file ({err})") from None
    if bad:
        raise ValueError(f"{field}: {path.name}: refers to other files ({', '.join(bad[:3])}): external links and "
                         f"external or virtual datasets are not accepted")
