"""Jobs in SQLite (WAL) under the gateway's data directory."""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from solver.states import JobState

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
  id TEXT PRIMARY KEY, case_json TEXT NOT NULL, case_name TEXT NOT NULL, ranks INTEGER NOT NULL,
  state TEXT NOT NULL, reason TEXT, created_ns INTEGER NOT NULL, updated_ns INTEGER NOT NULL,
  out_dir TEXT NOT NULL, pid INTEGER, resume INTEGER NOT NULL DEFAULT 0, slurm_id TEXT,
  dismissed INTEGER NOT NULL DEFAULT 0);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, created_ns);
"""
COLS = "id, case_json, case_name, ranks, state, reason, created_ns, updated_ns, out_dir, pid, resume, slurm_id, dismissed"


@dataclass
class Job:
    id: str
    case: dict
    case_name: str
    ranks: int
    state: JobState
    out_dir: str
    created_ns: int = field(default_factory=time.time_ns)
    updated_ns: int = field(default_factory=time.time_ns)
    reason: str | None = None
    pid: int | None = None
    resume: bool = False  # the next start continues from the checkpoint
    slurm_id: str | None = None  # the Slurm job of the current submission (Slurm launcher)
    dismissed: bool = False  # off the API's lists (OGC dismiss); the launcher still sees it to the end


class JobStore:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(path, check_same_thread=False)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.executescript(SCHEMA)
        have = {r[1] for r in self.db.execute("PRAGMA table_info(jobs)")}
        if "slurm_id" not in have:  # a store from before it
            self.db.execute("ALTER TABLE jobs ADD COLUMN slurm_id TEXT")
        if "dismissed" not in have:
            self.db.execute("ALTER TABLE jobs ADD COLUMN dismissed INTEGER NOT NULL DEFAULT 0")
        self.lock = threading.Lock()

    def _row(self, r) -> Job:
        return Job(r[0], json.loads(r[1]), r[2], r[3], JobState(r[4]), r[8], r[6], r[7], r[5], r[9], bool(r[10]), r[11],
                   bool(r[12]))

    def add(self, job: Job) -> None:
        with self.lock, self.db:
            self.db.execute("INSERT INTO jobs (id, case_json, case_name, ranks, state, reason, created_ns, updated_ns, "
                            "out_dir, pid, resume, slurm_id) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                            (job.id, json.dumps(job.case), job.case_name, job.ranks, job.state.value, job.reason,
                             job.created_ns, job.updated_ns, job.out_dir, job.pid, int(job.resume), job.slurm_id))

    def get(self, job_id: str, dismissed: bool = False) -> Job | None:
        """The job, or None (also for a dismissed one unless ``dismissed``)."""
        with self.lock:
            r = self.db.execute(f"SELECT {COLS} FROM jobs WHERE id = ?{'' if dismissed else ' AND NOT dismissed'}",
                                (job_id,)).fetchone()
        return self._row(r) if r else None

    def list(self, state: JobState | list[JobState] | None = None, limit: int = 50, offset: int = 0,
             dismissed: bool = False) -> tuple[list[Job], int]:
        """Jobs in ``state`` (one or a list; None: all), newest first; dismissed ones only if ``dismissed``."""
        states = [state] if isinstance(state, JobState) else state
        cond = ([f"state IN ({','.join('?' * len(states))})"] if states is not None else []) + \
            ([] if dismissed else ["NOT dismissed"])
        where, args = (f"WHERE {' AND '.join(cond)}" if cond else ""), [JobState(x).value for x in states or []]
        with self.lock:
            total = self.db.execute(f"SELECT count(*) FROM jobs {where}", args).fetchone()[0]
            rows = self.db.execute(f"SELECT {COLS} FROM jobs {where} ORDER BY created_ns DESC LIMIT ? OFFSET ?",
                                   args + [limit, offset]).fetchall()
        return [self._row(r) for r in rows], total

    def update(self, job_id: str, **fields) -> None:
        fields["updated_ns"] = time.time_ns()
        if "state" in fields:
            fields["state"] = JobState(fields["state"]).value
        for flag in ("resume", "dismissed"):
            if flag in fields:
                fields[flag] = int(fields[flag])
        cols = ", ".join(f"{k} = ?" for k in fields)
        with self.lock, self.db:
            self.db.execute(f"UPDATE jobs SET {cols} WHERE id = ?", [*fields.values(), job_id])

    def delete(self, job_id: str) -> None:
        with self.lock, self.db:
            self.db.execute("DELETE FROM jobs WHERE id = ?", (job_id,))
