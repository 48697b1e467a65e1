"""The typed case model: the one source of defaults for a run.

A case file is TOML whose tables override the defaults below; the REST gateway later
accepts the same model as JSON. Every field is at the *simulated* scale in SI units
(see "Conventions" in the system spec); ``output.report_scale`` (Froude lambda)
converts what is reported to ship scale. Unknown keys are rejected and every error
names the field path.
"""

from __future__ import annotations

import hashlib
import json
import os
import math
from pathlib import Path
from typing import Annotated, Literal, Union, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from solver.geometry import TankGeometry, make_tank
from solver.layout import LayoutError, layout_probes
from solver.names import BALANCE, KERNELS, LIMITERS, RIEMANN_SOLVERS, SCHEME_DEFAULTS, SHIFTING, WALL_MODELS

DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
DOF_UNITS = ("m", "m", "m", "deg", "deg", "deg")  # in files and outputs (radians inside)


class CaseError(ValueError):
    """A case that cannot be run; the message names the field path."""


def _numeric(annotation) -> bool:
    """Whether a field's type takes numbers (int, float, or a list, tuple or union of them)."""
    if annotation in (int, float):
        return True
    return any(_numeric(a) for a in get_args(annotation))


def _has_bool(value) -> bool:
    return isinstance(value, bool) or (isinstance(value, (list, tuple)) and any(_has_bool(v) for v in value))


class _Model(BaseModel):
    """Every case table: unknown keys refused; no infinite or NaN number anywhere (``1e309`` in
    TOML or JSON is infinite too), and no true/false where a number is expected (pydantic would
    take true as 1)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _numbers_are_not_booleans(cls, data):
        if isinstance(data, dict):
            for name, value in data.items():
                field = cls.model_fields.get(name)
                if field is not None and _has_bool(value) and _numeric(field.annotation):
                    raise PydanticCustomError("bool_for_number", "a number is expected, not {value}",
                                              {"field": name, "value": json.dumps(value)})
        return data


class Fluid(_Model):
    rho0: float = Field(1000.0, gt=0, description="reference density at the free surface [kg/m^3]")
    c0: float = Field(20.0, gt=0, description="artificial speed of sound, eq. (2)-(3) [m/s]")
    mu: float = Field(1.0e-3, ge=0, description="dynamic viscosity [Pa s]")
    g: float = Field(9.81, ge=0, description="gravity, along -z of the world frame [m/s^2]")
    Cs: float = Field(0.18, ge=0, description="Smagorinsky constant, eq. (7) [-]")


class BoxTank(_Model):
    kind: Literal["box"] = "box"
    breadth: float = Field(1.0, gt=0, description="extent along y (across the tank) [m]")
    height: float = Field(1.0, gt=0, description="extent along z (up) [m]")
    length: float = Field(1.0, gt=0, description="extent along x (3D only) [m]")


class PolygonTank(_Model):
    kind: Literal["polygon"] = "polygon"
    vertices: list[tuple[float, float]] = Field(
        ..., min_length=3, description="convex cross-section, (y, z) vertices in order [m]"
    )
    length: float = Field(1.0, gt=0, description="extrusion along x (3D only) [m]")


Tank = Annotated[Union[BoxTank, PolygonTank], Field(discriminator="kind")]


class FillWater(_Model):
    kind: Literal["fill"] = "fill"
    H: float = Field(0.5, gt=0, description="still-water fill height above the tank bottom [m]")
    mode1_amplitude: float = Field(
        0.0,
        description="initial first-mode standing-wave amplitude A, surface H + A cos(pi y'/B) "
        "for free-oscillation tests (rectangular tanks) [m]",
    )


class ColumnWater(_Model):
    kind: Literal["column"] = "column"
    y: tuple[float, float] = Field((0.0, 1.0), description="column extent along y [m]")
    z: tuple[float, float] = Field((0.0, 2.0), description="column extent along z [m]")
    x: tuple[float, float] | None = Field(None, description="column extent along x (3D; default: the whole length) [m]")


Water = Annotated[Union[FillWater, ColumnWater], Field(discriminator="kind")]


class Resolution(_Model):
    H_over_dr: float | None = Field(None, gt=0, description="water depth (fill H or column height) over dr [-]")
    dr: float | None = Field(None, gt=0, description="initial particle spacing [m]")
    h_over_dr: float | None = Field(None, ge=1.0, le=3.0, description="smoothing length over dr; kernel support "
                                    "is 2h; default per dims, solver.names.SCHEME_DEFAULTS [-]")
    cfl: float = Field(0.6, gt=0, le=1.0, description="dt = cfl h / c0, sec. 4.4 [-]")
    kernel: str = Field("wendland-c2", description=f"one of {sorted(KERNELS)}")
    riemann: str | None = Field(None, description=f"one of {sorted(RIEMANN_SOLVERS)}; default per dims")
    limiter: str = Field("vanleer", description=f"MUSCL slope limiter, one of {sorted(LIMITERS)}")
    balance: str | None = Field(None, description=f"the pressure reconstruction at a fluid pair, one of {sorted(BALANCE)}: "
                                "'hydrostatic' limits the dynamic pressure only (solver.names.BALANCE); default per dims")
    wall: str | None = Field(None, description=f"fluid-wall model, one of {sorted(WALL_MODELS)}; default per dims")
    shifting: str | None = Field(None, description=f"particle shifting, one of {sorted(SHIFTING)}; default per dims")
    skin: float = Field(0.3, ge=0.0, le=1.0, description="neighbour-list skin as a fraction of h [-]")
    collisions: float | None = Field(None, ge=0.0, lt=1.0, description="after each step, every pair of fluid particles "
                                     "closer than this many dr that approaches loses its relative normal velocity (an "
                                     "inelastic collision, momentum kept; physics.close_pair_collisions); 0: off; default "
                                     "per dims (2D 0.4: what keeps the 2D field from pairing without shifting, issue 34) [dr]")
    collisions_part: float | None = Field(None, ge=0.0, description="a pair closer than resolution.collisions dr is "
                                          "parted toward it, its relative normal velocity raised to (rc - r) / tau, tau = "
                                          "this many h/c0 (physics.close_pair_collisions); 0: an approach is only stopped; "
                                          "default per dims (issue 34) [h/c0]")
    consistency: float | None = Field(None, ge=0.0, description="after each step, the volumes of the particles "
                                      "farther than 2h from the walls and not in spray relaxed toward what their "
                                      "arrangement says (sum_j W_ij V_j against a uniform lattice's at the particle's "
                                      "lambda, the free surface included; physics.volume_consistency) over this many "
                                      "h/c0; 0: off; default per dims (600 in 2D and 3D: what keeps a storm's field "
                                      "from spreading, issue 34) [h/c0]")

    @model_validator(mode="after")
    def _check(self) -> "Resolution":
        if (self.H_over_dr is None) == (self.dr is None):
            raise ValueError("give exactly one of H_over_dr and dr")
        for field, table in (("kernel", KERNELS), ("riemann", RIEMANN_SOLVERS), ("limiter", LIMITERS), ("wall", WALL_MODELS),
                             ("shifting", SHIFTING), ("balance", BALANCE)):
            if getattr(self, field) is not None and getattr(self, field) not in table:
                raise ValueError(f"{field} {getattr(self, field)!r} is not one of {sorted(table)}")
        return self


class Time(_Model):
    t_end: float = Field(1.0, gt=0, description="end of the simulated time [s]")
    warmup: float = Field(0.0, ge=0, description="time after which impact statistics count [s]")


class NoMotion(_Model):
    kind: Literal["none"] = "none"
    pivot: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="(x, y, z) in the tank frame [m]")


class HarmonicMotion(_Model):
    kind: Literal["harmonic"] = "harmonic"
    pivot: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="(x, y, z) in the tank frame [m]")
    dof: Literal["surge", "sway", "heave", "roll", "pitch", "yaw"] = "sway"
    amplitude: float = Field(0.01, description="amplitude [m] (translations) or [deg] (rotations)")
    period: float = Field(1.0, gt=0, description="period [s]")
    ramp: float = Field(0.0, ge=0, description="C2 (quintic) ramp-up time of the amplitude [s]")


class FileMotion(_Model):
    kind: Literal["file"] = "file"
    pivot: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="(x, y, z) in the tank frame [m]")
    path: str = Field(..., description="CSV (t,surge,sway,heave,roll,pitch,yaw) or HDF5 motion history")
    scale: Literal["model", "ship"] | None = Field(
        None, description="scale of the file's values; must agree with the file's '# scale =' line if it has one"
    )
    time_offset: float = Field(0.0, ge=0, description="history time (converted to the simulated scale) at t = 0 [s]")


class Rao(_Model):
    gain: float = Field(0.0, description="static gain [m/m] (translations) or [deg/m] (rotations), simulated scale")
    period: float = Field(0.0, ge=0, description="natural period of the second-order response, 0 = flat [s]")
    damping: float = Field(0.1, gt=0, description="damping ratio [-]")
    phase: float = Field(0.0, description="phase relative to the wave [deg]")


class SeaStateMotion(_Model):
    kind: Literal["seastate"] = "seastate"
    pivot: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="(x, y, z) in the tank frame [m]")
    hs: float = Field(..., gt=0, description="significant wave height [m]")
    tz: float = Field(..., gt=0, description="zero-crossing period [s]")
    heading: float = Field(90.0, description="wave heading, 90 = beam seas [deg]")
    seed: int = Field(1, ge=0, description="seed of the random phases (same seed, same history)")
    rao: dict[Literal["surge", "sway", "heave", "roll", "pitch", "yaw"], Rao] = Field(
        default_factory=dict, description="second-order RAO per DOF (missing DOFs do not move)")
    rao_table: str | None = Field(None, description="CSV omega,<dof>_amp,<dof>_phase,... instead of rao")
    sample_dt: float = Field(0.01, gt=0, description="sampling of the synthesized history [s]")
    record: float = Field(..., gt=0, description="length of the synthesized record; fixes the frequency grid, so "
                          "the history does not depend on t_end [s]")
    time_offset: float = Field(0.0, ge=0, description="history time at t = 0 (start inside the record) [s]")
    amplify: dict[Literal["surge", "sway", "heave", "roll", "pitch", "yaw"], float] = Field(
        default_factory=dict, description="factor per DOF on the history (quick cases), default 1 [-]")


Motion = Annotated[Union[NoMotion, HarmonicMotion, FileMotion, SeaStateMotion], Field(discriminator="kind")]


class Probe(_Model):
    name: str = Field(..., min_length=1)
    position: list[float] = Field(..., description="point on a wall: (y, z) in 2D, (x, y, z) in 3D [m]")
    normal: list[float] = Field(..., description="inward wall normal, same components as position [-]")
    size: float = Field(0.0, ge=0, description="sensor face: length along the wall (2D) or diameter (3D), "
                        "over which the pressure is averaged; 0 = a point [m]")


class ProbeLayout(_Model):
    path: str = Field(..., description="probe layout CSV (name,x,y,z,nx,ny,nz), see solver/layout.py")
    scale: Literal["model", "ship"] | None = Field(None, description="scale of the file; overrides its '# scale =' line")
    section_x: float | None = Field(None, description="2D only: the section x whose probes are kept [m]")


class Output(_Model):
    dir: str = Field("out", description="output directory (relative to the working directory)")
    probe_every: int = Field(1, ge=1, description="probe sampling interval [steps]")
    probe_reading: Literal["wall-load", "shepard"] = Field(
        "wall-load", description="what a probe reads: 'wall-load', the normal load the wall model applies over "
        "the sensor face (its fluid-wall pairs and wall repulsion, per unit area); 'shepard', the kernel average "
        "of the particles' pressures extrapolated to the face with the body force (before 2026-12)")
    snapshot_every: float = Field(0.0, ge=0, description="particle snapshot interval, 0 = start and end only [s]")
    status_every: float = Field(1.0, gt=0, description="status/diagnostics interval [s of wall time]")
    report_scale: float = Field(1.0, ge=1.0, description="Froude lambda from simulated to reported (ship) scale [-]")
    checkpoint_every: int = Field(0, ge=0, description="checkpoint interval, 0 = none [steps]")
    checkpoint_wall: float = Field(0.0, ge=0, description="checkpoint interval, 0 = none [s of wall time]")
    checkpoint_keep: int = Field(3, ge=1, description="checkpoints kept [-]")


class Limits(_Model):
    max_drho: float = Field(0.3, gt=0, description="stop as diverged when max |drho/rho| passes this [-]")
    max_paired: float = Field(
        0.05, gt=0, le=1, description="stop as failed when this share of the particles has another within 0.3 dr "
        "(the field has collapsed: pairing); checked every 100 steps and at each snapshot [-]")
    max_thin: float = Field(
        0.5, gt=0, le=1, description="stop as failed when this share of the particles inside the water (away "
        "from a surface, spray or jet) has a kernel sum sum_j V_j W_ij below 0.9: most of the field has spread "
        "apart at unchanged volumes (0 on a still lattice, under 8 % in the storms that keep their volume); "
        "checked with max_paired [-]")
    probe_wet_fraction: float = Field(
        0.0, ge=0, lt=1, description="output.probe_reading 'shepard' only: kernel-sum fraction (of a half "
        "support) under which a probe reads dry (0 Pa); 0: wet whenever a fluid particle is within the kernel "
        "support 2h, as the wall force is [-]"
    )
    U_impact: float | None = Field(
        None, gt=0, description="impact velocity for the water-hammer limit rho c0 U (Table 3); "
        "default sqrt(g H) [m/s]")
    wc_drho: float = Field(
        0.01, gt=0, lt=1, description="weakly-compressible limit on max |drho/rho|: a run that passes it ends "
        "with a warning (and its statistics say so); also the reliability limit of the impact peaks, "
        "P = wc_drho rho0 c0^2 (Table 3, 1 %) [-]")
    wc_mach: float = Field(
        0.1, gt=0, lt=1, description="weakly-compressible limit on the max Mach number |u| / c0: a run that "
        "passes it ends with a warning (and its statistics say so) [-]")


class Case(_Model):
    name: str = Field("case", description="short name, used in outputs")
    description: str = Field("", description="what the case reproduces")
    dims: Literal[2, 3] = Field(2, description="2: transverse (y, z) section; 3: (x, y, z)")
    fluid: Fluid = Field(default_factory=Fluid)
    tank: Tank = Field(default_factory=BoxTank)
    water: Water = Field(default_factory=FillWater)
    resolution: Resolution = Field(default_factory=lambda: Resolution(H_over_dr=20))
    time: Time = Field(default_factory=Time)
    motion: Motion = Field(default_factory=NoMotion)
    probes: list[Probe] = Field(default_factory=list)
    probe_layout: ProbeLayout | None = Field(None, description="probes read from a layout file (added to probes)")
    output: Output = Field(default_factory=Output)
    limits: Limits = Field(default_factory=Limits)

    @model_validator(mode="after")
    def _check(self) -> "Case":
        for key, value in SCHEME_DEFAULTS[self.dims].items():
            if getattr(self.resolution, key) is None:
                setattr(self.resolution, key, value)
        _check_geometry(self)
        names = [p.name for p in self.probes]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"probes: duplicated names {sorted(dup)}")
        return self

    # ---- derived quantities -------------------------------------------------
    @property
    def water_depth(self) -> float:
        """Depth used by ``H_over_dr``: the fill height or the column height [m]."""
        w = self.water
        return w.H if isinstance(w, FillWater) else w.z[1] - w.z[0]

    @property
    def dr(self) -> float:
        r = self.resolution
        return r.dr if r.dr is not None else self.water_depth / r.H_over_dr

    @property
    def h(self) -> float:
        return self.resolution.h_over_dr * self.dr

    @property
    def dt(self) -> float:
        """Fixed time step dt = CFL h / c0 (sec. 4.4) [s]."""
        return self.resolution.cfl * self.h / self.fluid.c0

    @property
    def n_steps(self) -> int:
        return int(math.ceil(self.time.t_end / self.dt - 1e-9))

    def tank_geometry(self) -> TankGeometry:
        return make_tank(self.dims, tank_vertices(self.tank), self.tank.length)

    def resolved_dict(self) -> dict:
        return self.model_dump(mode="json")

    def input_files(self) -> dict[str, str]:
        """The files the run reads while it runs, by field path (a probe layout is read at
        validation and is in the resolved case already)."""
        m = self.motion
        if isinstance(m, FileMotion):
            return {"motion.path": m.path}
        if isinstance(m, SeaStateMotion) and m.rao_table is not None:
            return {"motion.rao_table": m.rao_table}
        return {}

    def input_digests(self) -> dict[str, dict]:
        """{field: {"path", "sha256"}} of ``input_files``; CaseError naming the field when one
        cannot be read."""
        return {f: {"path": p, "sha256": file_digest(p, f)} for f, p in self.input_files().items()}

    def case_hash(self, digests: dict[str, dict] | None = None) -> str:
        """The resolved case and the content of every file it reads (format ``CASE_HASH_VERSION``;
        version 1, before issue 15, was the resolved case alone). ``digests``: ``input_digests()``
        taken already (a run hashes the inputs it read), else taken now."""
        blob = json.dumps(self.resolved_dict(), sort_keys=True, separators=(",", ":"))
        h = hashlib.sha256(blob.encode())
        for f, d in sorted((self.input_digests() if digests is None else digests).items()):
            h.update(f"\n{f}={d['sha256']}".encode())
        return h.hexdigest()[:16]


#: 2: the case hash covers the content of the input files (motion history, RAO table)
CASE_HASH_VERSION = 2
_DIGESTS: dict[tuple, str] = {}


def file_digest(path: str, field: str) -> str:
    """sha256 of a file's bytes, cached by (path, size, mtime)."""
    try:
        st = os.stat(path)
        k = (path, st.st_size, st.st_mtime_ns)
        if k not in _DIGESTS:
            h = hashlib.sha256()
            with open(path, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
            _DIGESTS[k] = h.hexdigest()
        return _DIGESTS[k]
    except OSError as err:
        raise CaseError(f"{field}: cannot read {path}: {err.strerror or err}") from None


def tank_vertices(tank) -> list[tuple[float, float]]:
    if isinstance(tank, BoxTank):
        return [(0.0, 0.0), (tank.breadth, 0.0), (tank.breadth, tank.height), (0.0, tank.height)]
    return list(tank.vertices)


def _check_geometry(case: Case) -> None:
    """Physical consistency of tank, water, resolution and probes (raises ValueError)."""
    try:
        geo = case.tank_geometry()
    except ValueError as err:
        raise ValueError(f"tank.vertices: {err}") from None
    lo, hi = geo.bounds()
    size = float(np.min((hi - lo)[1:] if case.dims == 2 else (hi - lo)))
    w = case.water
    if isinstance(w, FillWater):
        if w.H > geo.zmax - geo.zmin:
            raise ValueError(f"water.H: fill height {w.H} m is above the tank ({geo.zmax - geo.zmin} m high)")
        if abs(w.mode1_amplitude) >= min(w.H, geo.zmax - geo.zmin - w.H) and w.mode1_amplitude != 0:
            raise ValueError("water.mode1_amplitude: the perturbed surface leaves the tank")
    else:
        corners = [(0.0 if w.x is None else w.x[i % 2], w.y[i // 2 % 2], w.z[i // 4]) for i in range(8)]
        if w.y[1] <= w.y[0] or w.z[1] <= w.z[0] or (w.x is not None and w.x[1] <= w.x[0]):
            raise ValueError("water: column ranges must be increasing")
        pts = np.array(corners)
        if case.dims == 2:
            pts[:, 0] = 0.0
        if np.any(geo.outside(pts) > 1e-9 * size):
            raise ValueError("water: the column is not inside the tank")
    if case.dr > size / 4:
        raise ValueError(f"resolution: dr = {case.dr:.4g} m is too coarse for a tank {size:.4g} m across")
    if case.dims == 2 and isinstance(case.motion, HarmonicMotion) and case.motion.dof not in ("sway", "heave", "roll"):
        raise ValueError(f"motion.dof: a 2D (y, z) run moves only in sway, heave and roll, not {case.motion.dof}")
    for k, pr in enumerate(case.probes):
        if len(pr.position) != case.dims or len(pr.normal) != case.dims:
            raise ValueError(f"probes.{k}: position and normal need {case.dims} components in {case.dims}D")
        if np.linalg.norm(pr.normal) == 0:
            raise ValueError(f"probes.{k}.normal: zero vector")
        r = np.array([[0.0] * (3 - case.dims) + list(pr.position)])
        if geo.outside(r)[0] > 1e-3 * size or geo.outside(r)[0] < -1e-3 * size:
            raise ValueError(f"probes.{k}.position: probe {pr.name!r} is not on a wall")


def format_validation_error(err: ValidationError) -> str:
    """One line per problem, each starting with the dotted field path."""
    lines = []
    for e in err.errors():
        path = [*e["loc"], e["ctx"]["field"]] if e["type"] == "bool_for_number" else e["loc"]
        loc = ".".join(str(p) for p in path if not (isinstance(p, str) and p in ("box", "polygon", "fill", "column", "none", "harmonic", "file", "seastate")))
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"{loc}: {msg}" if loc else msg)
    return "\n".join(lines)


#: the variant a table gets when it does not say ``kind``
_DEFAULT_KINDS = {"tank": "box", "water": "fill", "motion": "none"}


def build_case(data: dict, *, base_dir: Path | None = None) -> Case:
    """Validate a case from a mapping; raise CaseError naming the field path."""
    data = dict(data)
    for key, kind in _DEFAULT_KINDS.items():
        if isinstance(data.get(key), dict) and "kind" not in data[key]:
            data[key] = {"kind": kind, **data[key]}
    try:
        case = Case.model_validate(data)
    except ValidationError as err:
        raise CaseError(format_validation_error(err)) from None
    if isinstance(case.motion, FileMotion):
        case.motion.path = _resolve(case.motion.path, base_dir)
    if isinstance(case.motion, SeaStateMotion) and case.motion.rao_table is not None:
        case.motion.rao_table = _resolve(case.motion.rao_table, base_dir)
    if case.probe_layout is not None:
        lay = case.probe_layout
        try:
            extra = layout_probes(Path(_resolve(lay.path, base_dir)), dims=case.dims, lam=case.output.report_scale,
                                  scale=lay.scale, section_x=lay.section_x)
        except LayoutError as err:
            raise CaseError(str(err)) from None
        data = case.resolved_dict()
        data["probes"] = data["probes"] + extra
        data["probe_layout"] = None  # now explicit: the resolved case stands alone
        return build_case(data, base_dir=base_dir)
    return case


def _resolve(path: str, base_dir: Path | None) -> str:
    p = Path(path)
    return str((base_dir / p).resolve()) if base_dir is not None and not p.is_absolute() else path
