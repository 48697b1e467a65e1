"""The one stand-in of the gateway tests: a launcher that accepts jobs and never starts
them (for schemathesis, which submits, pauses and cancels thousands of generated jobs).
Everything else is the real gateway: ``python -m tests.gateway.standin DATA PORT TOKENS``
serves it with uvicorn on 127.0.0.1."""

from __future__ import annotations

import sys
from pathlib import Path

import uvicorn

from gateway.app import Settings, create_app
from gateway.launcher import LocalLauncher


class AcceptingLauncher(LocalLauncher):
    """Jobs stay ``queued`` until paused, resumed or cancelled through the state table."""

    def tick(self) -> None:
        pass

    def command_job(self, job, command: str) -> None:  # never reached: no job is ever running
        raise AssertionError("the stand-in launcher runs no jobs")


if __name__ == "__main__":
    data, port, tokens = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    app = create_app(Settings(data=data, port=port, tokens=tokens), launcher_factory=AcceptingLauncher)
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning")
