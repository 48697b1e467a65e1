"""The job state x action table of the REST API, in one place (the README shows it too).

A cell is the state the job goes to (``pausing`` and ``cancel`` of a running job complete
when its processes exit), or ``None``: the action is refused with 409 and the current state.

=========  ==========  ==========  ==========
state      pause       resume      cancel
=========  ==========  ==========  ==========
queued     paused      -           cancelled
running    pausing     -           cancelled
pausing    -           -           cancelled
paused     -           queued      cancelled
completed  -           -           -
failed     -           queued*     -
cancelled  -           -           -
=========  ==========  ==========  ==========

``*``: a failed job resumes only from a verified checkpoint and when it did not fail by
divergence (``resume_refusal``): a rank or node that died, a time limit, a killed launcher.
"""

from __future__ import annotations

import json
from pathlib import Path

from solver import checkpoint
from solver.states import JobState as S

ACTIONS = ("pause", "resume", "cancel")

TABLE: dict[S, dict[str, S | None]] = {
    S.QUEUED: {"pause": S.PAUSED, "resume": None, "cancel": S.CANCELLED},
    S.RUNNING: {"pause": S.PAUSING, "resume": None, "cancel": S.CANCELLED},
    S.PAUSING: {"pause": None, "resume": None, "cancel": S.CANCELLED},
    S.PAUSED: {"pause": None, "resume": S.QUEUED, "cancel": S.CANCELLED},
    S.COMPLETED: {"pause": None, "resume": None, "cancel": None},
    S.FAILED: {"pause": None, "resume": S.QUEUED, "cancel": None},
    S.CANCELLED: {"pause": None, "resume": None, "cancel": None},
}
FINAL = {S.COMPLETED, S.FAILED, S.CANCELLED}


class Conflict(Exception):
    def __init__(self, state: S, action: str):
        super().__init__(f"cannot {action} a job that is {state.value}")
        self.state, self.action = state, action


def after(state: S, action: str) -> S:
    """The state ``action`` leads to from ``state``; Conflict when the table refuses it."""
    target = TABLE[state][action]
    if target is None:
        raise Conflict(state, action)
    return target


def resume_refusal(out_dir: Path, verify: bool = True) -> str | None:
    """Why a failed job's run directory cannot be resumed, or None: it diverged (a resume
    would diverge again), or it has no checkpoint that verifies (``verify=False``: no
    checkpoint file at all, the cheap look of a job listing)."""
    try:
        run = json.loads((Path(out_dir) / "run.json").read_text())
    except (OSError, ValueError):
        run = {}
    if isinstance(run, dict) and run.get("failure") == "diverged":
        return f"it diverged ({run.get('reason')}): a resume would diverge again; submit a changed case"
    if not verify:
        return None if any((Path(out_dir) / "checkpoints").glob("ckpt_*.h5")) else "no checkpoint to resume from"
    try:
        checkpoint.newest_valid(Path(out_dir) / "checkpoints", log=lambda *_a, **_k: None)
    except checkpoint.CheckpointError as err:
        return f"no verified checkpoint to resume from ({err})"
    return None
