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
failed     -           -           -
cancelled  -           -           -
=========  ==========  ==========  ==========
"""

from __future__ import annotations

from solver.states import JobState as S

ACTIONS = ("pause", "resume", "cancel")

TABLE: dict[S, dict[str, S | None]] = {
    S.QUEUED: {"pause": S.PAUSED, "resume": None, "cancel": S.CANCELLED},
    S.RUNNING: {"pause": S.PAUSING, "resume": None, "cancel": S.CANCELLED},
    S.PAUSING: {"pause": None, "resume": None, "cancel": S.CANCELLED},
    S.PAUSED: {"pause": None, "resume": S.QUEUED, "cancel": S.CANCELLED},
    S.COMPLETED: {"pause": None, "resume": None, "cancel": None},
    S.FAILED: {"pause": None, "resume": None, "cancel": None},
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
