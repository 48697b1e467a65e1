"""Built-in cases and case files: loading TOML, applying ``--set`` overrides."""

from __future__ import annotations

import tomllib
from pathlib import Path

import tomli_w

from solver.case import Case, CaseError, build_case
from solver.textfile import read_text

CASES_DIR = Path(__file__).parent / "cases"


def builtin_names() -> list[str]:
    return sorted(p.stem for p in CASES_DIR.glob("*.toml"))


def builtin_description(name: str) -> str:
    data = tomllib.loads((CASES_DIR / f"{name}.toml").read_text())
    return data.get("description", "")


def parse_override(item: str) -> tuple[list[str], object]:
    """``key.path=value`` with value parsed as TOML (a bare word becomes a string)."""
    if "=" not in item:
        raise CaseError(f"--set {item!r}: expected key.path=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise CaseError(f"--set {item!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    for item in overrides:
        path, value = parse_override(item)
        node = data
        for k in path[:-1]:
            nxt = node.setdefault(k, {})
            if not isinstance(nxt, dict):
                raise CaseError(f"--set {item!r}: {k} is not a table")
            node = nxt
        node[path[-1]] = value
    return data


def deep_merge(base: dict, over: dict) -> dict:
    """``over`` on top of ``base``: tables merge key by key, anything else replaces; a table
    that names another ``kind`` (a file motion over a harmonic one) replaces the table."""
    out = dict(base)
    for k, v in over.items():
        merge = isinstance(v, dict) and isinstance(out.get(k), dict) and v.get("kind", out[k].get("kind")) == out[k].get("kind")
        out[k] = deep_merge(out[k], v) if merge else v
    return out


def read_case_data(name_or_path: str, _seen: tuple = ()) -> tuple[dict, Path | None]:
    """The raw mapping of a case file or built-in case, and the directory it is relative to.

    A top-level ``extends = "NAME"`` starts from another case (built-in name or a path
    relative to this file) and overrides it table by table.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise CaseError(f"{name_or_path}: no such case file")
        src, base = read_text(p, name_or_path, CaseError), p.parent
    elif (CASES_DIR / f"{name_or_path}.toml").is_file():
        src, base = (CASES_DIR / f"{name_or_path}.toml").read_text(encoding="utf-8"), CASES_DIR
    else:
        raise CaseError(f"{name_or_path}: neither a case file nor a built-in case ({', '.join(builtin_names())})")
    try:
        data = tomllib.loads(src)
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"{name_or_path}: malformed TOML: {err}") from None
    parent = data.pop("extends", None)
    if parent is None:
        return data, base
    if not isinstance(parent, str):
        raise CaseError(f"{name_or_path}: extends must be a case name or path")
    if parent in _seen:
        raise CaseError(f"{name_or_path}: extends loops back to {parent}")
    target = parent if (CASES_DIR / f"{parent}.toml").is_file() else str(base / parent)
    pdata, _ = read_case_data(target, _seen + (parent,))
    return deep_merge(pdata, data), base


def load_case(name_or_path: str, overrides: list[str] | None = None) -> Case:
    data, base = read_case_data(name_or_path)
    return build_case(apply_overrides(data, list(overrides or [])), base_dir=base)


def case_to_toml(case: Case) -> str:
    return tomli_w.dumps(_drop_none(case.resolved_dict()))


def _drop_none(obj):
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj
