"""JSON messages (JSON Schema in MCAP): meta, status, log, particle info, control.

Every quantity is at the simulated scale in SI units unless its name says ``_ship``;
``report_scale`` (Froude lambda) in the meta converts to ship scale.
"""

from __future__ import annotations

import json
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from solver.states import RunState


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid")

    def encode(self) -> bytes:
        return self.model_dump_json().encode()

    @classmethod
    def decode(cls, data: bytes):
        return cls.model_validate_json(data)


class ProbeInfo(_Msg):
    name: str
    position: tuple[float, float, float]  # tank frame [m]
    normal: tuple[float, float, float]  # unit, into the fluid


class TankInfo(_Msg):
    dims: Literal[2, 3]
    section: list[tuple[float, float]]  # convex (y, z) cross-section, counter-clockwise [m]
    length: float  # extent along x [m] (3D; 0 in 2D, where the run lives in x = 0)
    pivot: tuple[float, float, float]  # centre of the tank's rotations [m]


class Meta(_Msg):
    """What every consumer needs to interpret a job's streams."""

    wire_version: str
    job: str
    case_name: str
    case_hash: str
    case: dict  # the resolved case (the typed model's JSON)
    dims: int
    particles: int
    ranks: int
    dt: float  # [s]
    t_end: float  # [s]
    probe_every: int
    report_scale: float  # Froude lambda: ship = model x lambda (lengths, pressures)
    warmup: float  # [s] excluded from impact statistics
    epoch: int
    resume_step: int | None
    tank: TankInfo
    probes: list[ProbeInfo]
    limits: dict[str, float]  # p_reliable, p_hammer, p_cap [Pa]
    rho0: float  # [kg/m^3]
    g: float  # [m/s^2]
    fill_height: float  # [m]
    out_dir: str  # where the solver writes probes.h5 (the ground truth) on its host
    host: str
    started_ns: int


class Status(_Msg):
    state: RunState
    step: int
    time: float  # [s]
    dt: float  # [s]
    t_end: float  # [s]
    steps_per_s: float
    eta_s: float | None  # None while unknown
    particles: int
    ranks: int
    cpu_efficiency_us: float
    max_mach: float
    max_drho: float
    volume_drift: float
    imbalance: float
    last_checkpoint: int | None
    epoch: int
    snapshots_dropped: int = 0  # superseded under back-pressure (stream only; files keep all)
    probe_batches_dropped: int = 0  # the stream gave up after the stall bound (probes.h5 keeps them)
    queue_depth: int = 0


class Log(_Msg):
    level: Literal["debug", "info", "warning", "error"]
    source: str  # solver, recorder, analytics, gateway...
    message: str
    t_ns: int
    data: dict = Field(default_factory=dict)


class ParticlesInfo(_Msg):
    """Names the snapshot that the PointCloud with the same ``seq`` carries."""

    seq: int
    epoch: int
    step: int
    time: float  # [s]
    rank: int
    points: int
    particles: int  # before decimation
    decimation: int  # every k-th particle by id


class Control(_Msg):
    command: Literal["pause", "stop", "checkpoint"]
    request_id: str = ""
    by: str = ""


MODELS: dict[str, type[_Msg]] = {
    "slosh.v1.Meta": Meta,
    "slosh.v1.Status": Status,
    "slosh.v1.Log": Log,
    "slosh.v1.ParticlesInfo": ParticlesInfo,
    "slosh.v1.Control": Control,
}


def json_schema(name: str) -> bytes:
    return json.dumps(MODELS[name].model_json_schema(), sort_keys=True).encode()
