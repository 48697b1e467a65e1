"""A job's impact record: SQLite (WAL) in the job's analytics directory. Impacts, the
latest statistics and the engine state are written in one transaction, so a killed
service restarts from a consistent point."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from services.analytics.pot import Impact

_COLS = ("probe", "epoch", "step", "t_peak", "p_max", "p_max_raw", "p_total", "p_static", "rise_half", "decay_half",
         "rise_threshold", "decay_threshold", "duration", "t_start", "closed_step")

SCHEMA = f"""
CREATE TABLE IF NOT EXISTS impacts (seq INTEGER PRIMARY KEY, {', '.join(c + (' TEXT' if c == 'probe' else ' REAL') for c in _COLS)},
    flags TEXT NOT NULL, UNIQUE (probe, step));
CREATE INDEX IF NOT EXISTS impacts_probe ON impacts (probe, p_max);
CREATE TABLE IF NOT EXISTS kv (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


class Store:
    """``<dir>/impacts.sqlite``: table ``impacts`` (seq = order of closing, simulated scale SI,
    flags comma-separated) and ``kv`` (``state``: the engine; ``stats``: the latest StatsMsg)."""

    def __init__(self, directory: Path):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / "impacts.sqlite"
        self.db = sqlite3.connect(self.path)
        self.db.execute("PRAGMA journal_mode=WAL")
        # WAL + NORMAL: a commit survives the service being killed (what restart-safety needs);
        # only a power cut can lose the last commits, which the restart then recomputes
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript(SCHEMA)

    def impacts(self) -> list[Impact]:
        rows = self.db.execute(f"SELECT {', '.join(_COLS)}, flags FROM impacts ORDER BY seq").fetchall()
        out = []
        for r in rows:
            d = dict(zip(_COLS, r[:-1]))
            d["epoch"], d["step"], d["closed_step"] = int(d["epoch"]), int(d["step"]), int(d["closed_step"])
            out.append(Impact(**d, flags=[f for f in r[-1].split(",") if f]))
        return out

    def get(self, key: str):
        row = self.db.execute("SELECT value FROM kv WHERE key = ?", (key,)).fetchone()
        return json.loads(row[0]) if row else None

    def commit(self, new: list[Impact], first_seq: int, state: dict | None = None, stats_json: str | None = None) -> None:
        with self.db:
            self.db.executemany(
                f"INSERT OR REPLACE INTO impacts (seq, {', '.join(_COLS)}, flags) VALUES ({', '.join('?' * (len(_COLS) + 2))})",
                [(first_seq + k, *(getattr(i, c) for c in _COLS), ",".join(i.flags)) for k, i in enumerate(new)])
            if state is not None:
                self.db.execute("INSERT OR REPLACE INTO kv VALUES ('state', ?)", (json.dumps(state),))
            if stats_json is not None:
                self.db.execute("INSERT OR REPLACE INTO kv VALUES ('stats', ?)", (stats_json,))

    def put(self, key: str, value) -> None:
        with self.db:
            self.db.execute("INSERT OR REPLACE INTO kv VALUES (?, ?)", (key, json.dumps(value)))

    def close(self) -> None:
        self.db.close()
