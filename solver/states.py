"""The run and job states of the system spec, defined once and used everywhere."""

from enum import Enum


class RunState(str, Enum):
    """A solver run: ``running`` while it goes, then one of the four final states."""

    RUNNING = "running"
    COMPLETED = "completed"
    PAUSED = "paused"
    CANCELLED = "cancelled"
    FAILED = "failed"


class JobState(str, Enum):
    """A gateway job; a resumed job goes back through ``queued`` when it must wait."""

    QUEUED = "queued"
    RUNNING = "running"
    PAUSING = "pausing"
    PAUSED = "paused"
    COMPLETED = "completed"
    FAILED = "failed"
    CANCELLED = "cancelled"
