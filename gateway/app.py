"""The REST gateway (FastAPI; OpenAPI at /openapi.json, Swagger UI at /docs and ReDoc at
/redoc from local assets). Two faces over one job implementation: OGC API - Processes -
Part 1: Core at the root (gateway/ogc.py: /, /conformance, /processes, /jobs, with pause and
resume as an extension) and the ``/v1`` API the jobs page and ``slosh submit|jobs|...`` use
(its ``paused`` state after GA4GH WES). Every error is an RFC 9457 problem (gateway/problems.py).
Depends on the case model and the job states, never on solver internals.

Auth: bearer tokens, roles ``viewer`` (read) and ``operator`` (submit, pause, resume,
cancel), from ``<data>/tokens.json`` (generated owner-only on first start and printed) or
``SLOSH_GATEWAY_TOKENS`` (``token:role,token:role``); compared in constant time.
"""

import hmac
import json
import re
import secrets
import shutil
import sqlite3
import threading
import uuid
from argparse import ArgumentTypeError
from contextlib import asynccontextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi_offline import FastAPIOffline
from pydantic import BaseModel, Field, StrictInt, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from gateway import ogc, problems
from gateway.inputs import MAX_FILES, NAME, confine_paths, write_uploads
from gateway.launcher import LocalLauncher
from gateway.states import ACTIONS, FINAL, TABLE, Conflict, after, resume_refusal
from gateway.store import Job, JobStore
from solver.argtypes import size
from solver.case import CaseError, build_case
from solver.estimate import check_resources
from solver.library import apply_overrides, builtin_description, builtin_names, load_case, read_case_data
from solver.motion import motion_from_case
from solver.private import private_dir, write_private
from solver.states import JobState


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="SLOSH_GATEWAY_")
    data: Path = Path.home() / ".local" / "share" / "slosh" / "gateway"
    host: str = "127.0.0.1"
    port: int = 8080
    tokens: str = ""  # token:role,token:role (else <data>/tokens.json)
    connect: str | None = None  # Zenoh router for the jobs' streams
    cores: int | None = None
    threads: int = 1  # numba threads per rank
    max_body: int = 64 << 20  # [bytes] (uploaded motion histories travel in the body)
    launcher: Literal["local", "slurm"] = "local"
    slurm_template: Path | None = None  # default deploy/slurm/slosh-job.sbatch
    slurm_options: str = ""  # extra sbatch options, e.g. "--partition=compute --account=lng"
    slurm_time: str = ""  # --time of each submission, e.g. 2-00:00:00 (a checkpoint comes before it)
    slurm_grace: int = 300  # [s] before the time limit: checkpoint, exit, resubmit
    slurm_poll: float = Field(2.0, gt=0)  # [s] between the launcher's squeue calls (2 s is gentle on slurmctld)
    viewer_url: str = ""  # the Rerun web viewer the jobs page links to (`slosh up` sets it)
    #: memory a Slurm job may use, e.g. 64GiB (a submission whose estimate exceeds it is refused;
    #: empty: not checked, Slurm's own limit applies); local runs are checked against this host's
    job_memory: int | None = None  # [bytes]; the environment may say 64GiB

    @field_validator("job_memory", mode="before")
    @classmethod
    def _size(cls, value):
        """``64GiB`` (or a number of bytes); empty: no limit."""
        if not isinstance(value, str):
            return value
        if not value.strip():
            return None
        try:
            return size(value)
        except ArgumentTypeError as err:
            raise ValueError(str(err)) from None


def load_tokens(s: Settings, announce=print) -> dict[str, str]:
    if s.tokens:
        pairs = [p.split(":", 1) for p in s.tokens.split(",") if p]
        return {t: r for t, r in pairs}
    path = s.data / "tokens.json"
    if not path.exists():
        s.data.mkdir(parents=True, exist_ok=True)
        toks = {secrets.token_urlsafe(24): "operator", secrets.token_urlsafe(24): "viewer"}
        write_private(path, json.dumps(toks))
        announce(f"generated API tokens in {path} (owner-only): operator {next(iter(toks))}")
    return json.loads(path.read_text())


# ---- models ----------------------------------------------------------------------------
NO_NUL = r"^[^\x00]*$"  # a NUL byte reaches no handler (the middleware refuses it)
BASE64 = r"^(?:[A-Za-z0-9+/]{4})*(?:[A-Za-z0-9+/]{2}==|[A-Za-z0-9+/]{3}=)?$"


class JobCreate(BaseModel):
    model_config = {"extra": "forbid"}
    case: Annotated[str, Field(json_schema_extra={"enum": builtin_names()})] | dict = Field(
        ..., description="a built-in case name (GET /v1/cases) or an inline case (the case model, as in a case file)")
    overrides: list[str] = Field(default_factory=list, max_length=64, description="KEY.PATH=VALUE")
    ranks: StrictInt = Field(1, ge=1, le=256, description="MPI ranks (an integer: true or 2.0 is refused)")
    files: dict[Annotated[str, Field(pattern=NAME.pattern.join("^$"))], Annotated[str, Field(pattern=BASE64)]] = Field(
        default_factory=dict, max_length=MAX_FILES, description="files the case names (motion history, RAO table, "
        "probe layout): bare name -> base64 content, stored in the job's inputs/")


class Link(BaseModel):
    href: str
    rel: str


class Progress(BaseModel):
    time: float  # [s, simulated]
    t_end: float
    fraction: float
    steps: int
    steps_per_s: float
    eta_s: float | None


class JobPublic(BaseModel):
    jobID: str
    status: JobState
    case: str
    ranks: int
    message: str | None = None
    created_ns: int
    updated_ns: int
    progress: Progress | None = None
    last_checkpoint: int | None = None
    impacts: int | None = None
    worst_peak_bar_ship: float | None = None
    actions: list[Literal["pause", "resume", "cancel"]] = Field(description="what the state table allows now")
    links: list[Link]


class JobList(BaseModel):
    jobs: list[JobPublic]
    total: int
    links: list[Link]


def _impact_db(job: Job) -> Path:
    return Path(job.out_dir) / "analytics" / "impacts.sqlite"


def job_stats(job: Job) -> dict | None:
    """The job's statistics (slosh.v1.Stats): the final ones, else the newest live ones, else None."""
    path = Path(job.out_dir) / "analytics" / "stats.json"
    if path.exists():
        return json.loads(path.read_text())
    db = _impact_db(job)
    if db.exists():
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
            row = con.execute("SELECT value FROM kv WHERE key = 'stats'").fetchone()
        if row:
            return json.loads(row[0])
    return None


def public(job: Job, viewer_url: str = "") -> JobPublic:
    base = f"/v1/jobs/{job.id}"
    links = [Link(href=base, rel="self")] + [Link(href=f"{base}/{a}", rel=a)
                                             for a in (*ACTIONS, "impacts", "stats", "log", "artifacts")]
    if viewer_url:  # the job is the recording named by its ID in the viewer
        links.append(Link(href=viewer_url, rel="viewer"))
    out = Path(job.out_dir)
    progress = last_ck = n_imp = worst = None
    try:
        st = json.loads((out / "status.json").read_text())
        progress = Progress(time=st["time"], t_end=st["t_end"], fraction=min(1.0, st["time"] / st["t_end"]) if st["t_end"] else 1.0,
                            steps=st["step"], steps_per_s=st["steps_per_s"], eta_s=st["eta_s"])
        last_ck = st["last_checkpoint"]
    except (OSError, ValueError, KeyError):
        pass
    if _impact_db(job).exists():
        try:
            with sqlite3.connect(f"file:{_impact_db(job)}?mode=ro", uri=True) as con:
                n_imp, pmax = con.execute("SELECT count(*), max(p_max) FROM impacts").fetchone()
            lam = float(job.case["output"]["report_scale"])
            worst = pmax * lam / 1e5 if pmax is not None else None
        except sqlite3.Error:
            pass
    return JobPublic(jobID=job.id, status=job.state, case=job.case_name, ranks=job.ranks, message=job.reason,
                     created_ns=job.created_ns, updated_ns=job.updated_ns, progress=progress, last_checkpoint=last_ck,
                     impacts=n_imp, worst_peak_bar_ship=worst, links=links,
                     actions=[a for a in ACTIONS if TABLE[job.state][a] is not None
                              and not (job.state is JobState.FAILED and resume_refusal(Path(job.out_dir), verify=False))])


# OpenAPI links from a submitted job to what can be done with it (clients and schemathesis' stateful phase follow them)
JOB_LINKS = {op: {"operationId": op, "parameters": {"job_id": "$response.body#/jobID"}}
             for op in ("getJob", "pauseJob", "resumeJob", "cancelJob", "getImpacts", "getStats", "getLog", "listArtifacts",
                        "dismissJob")}


# ---- the app -----------------------------------------------------------------------------
def create_app(settings: Settings | None = None, launcher_factory=None) -> FastAPI:
    s = settings or Settings()
    store = JobStore(private_dir(s.data) / "jobs.sqlite")
    if launcher_factory is None:
        if s.launcher == "slurm":
            from gateway.slurm import SlurmLauncher as launcher_factory
        else:
            launcher_factory = LocalLauncher
    launcher = launcher_factory.from_settings(store, s)
    tokens = load_tokens(s)
    stop = threading.Event()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        launcher.reconcile()  # what ran while the gateway was down
        t = threading.Thread(target=launcher.run_forever, args=(stop,), daemon=True)
        t.start()
        yield
        stop.set()

    app: FastAPI = FastAPIOffline(title="slosh gateway", version="1", lifespan=lifespan)
    problems.install(app, bad_request_prefixes=("/processes",))
    bearer = HTTPBearer(auto_error=False, scheme_name="bearer",
                        description="a token of <data>/tokens.json or SLOSH_GATEWAY_TOKENS; role viewer (read) or "
                                    "operator (also submit, pause, resume, cancel, dismiss)")

    def role(cred: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]) -> str:
        if cred is None:
            raise HTTPException(401, "a bearer token is required (Authorization: Bearer <token>)",
                                headers={"WWW-Authenticate": "Bearer"})
        given = cred.credentials.strip().encode()
        found = None
        for tok, r in tokens.items():
            if hmac.compare_digest(given, tok.encode()):
                found = r
        if found is None:
            raise HTTPException(401, "unknown token", headers={"WWW-Authenticate": "Bearer"})
        return found

    def operator(r: Annotated[str, Depends(role)]) -> str:
        if r != "operator":
            raise HTTPException(403, "this needs the operator role")
        return r

    Viewer = Annotated[str, Depends(role)]
    Operator = Annotated[str, Depends(operator)]

    @app.middleware("http")
    async def limit_size(request: Request, call_next):
        n = request.headers.get("content-length")
        if n is not None and (not n.isdigit() or int(n) > s.max_body):
            return problems.problem(None, 413, f"request body over {s.max_body} bytes")
        # a NUL byte reaches no handler: as a path it makes the OS call raise (an HTTP 500 before)
        if "\x00" in request.url.path:
            return problems.problem(None, 422, "path: a NUL byte is not allowed")
        for key, value in request.query_params.multi_items():
            if "\x00" in key or "\x00" in value:
                return problems.problem(request.url.path, 422,
                                        f"query parameter {key.replace(chr(0), '')!r}: a NUL byte is not allowed")
        return await call_next(request)

    page = (Path(__file__).parent / "static" / "jobs.html").read_text()

    def jobs_page() -> HTMLResponse:
        """The jobs page (at / for a browser; its data come from /v1 with the token it asks for)."""
        return HTMLResponse(page, headers={"Content-Security-Policy": "default-src 'self'; style-src 'self' 'unsafe-inline'; "
                                                                      "script-src 'self' 'unsafe-inline'; frame-ancestors 'none'"})

    @app.get("/healthz")
    def healthz() -> dict:
        return {"status": "ok"}

    cases = APIRouter(prefix="/v1/cases", tags=["cases"])

    @cases.get("", operation_id="listCases", responses=problems.responses(401))
    def list_cases(_: Viewer) -> list[dict]:
        return [{"name": n, "description": builtin_description(n)} for n in builtin_names()]

    @cases.get("/{name}", operation_id="getCase", responses=problems.responses(401, 404))
    def get_case(name: str, _: Viewer) -> dict:
        if name not in builtin_names():
            raise HTTPException(404, f"no built-in case {name!r}")
        return load_case(name, []).resolved_dict()

    jobs = APIRouter(prefix="/v1/jobs", tags=["jobs"])

    def find(job_id: str) -> Job:
        j = store.get(job_id)
        if j is None:
            raise HTTPException(404, f"no job {job_id!r}")
        return j

    def create(body: JobCreate, bad_status: int = 422) -> Job:
        """The one way a job is made (POST /v1/jobs, and OGC's execution with ``bad_status`` 400):
        the case read, confined, built and checked against the resources, then queued."""
        name = re.sub(r"[^A-Za-z0-9._-]", "_", body.case if isinstance(body.case, str) else str(body.case.get("name", "case")))
        job_id = f"{name.lstrip('-.')[:40] or 'case'}-{uuid.uuid4().hex[:8]}"  # never an option or a dot name
        out = s.data / "jobs" / job_id
        try:
            if isinstance(body.case, str):
                if body.case not in builtin_names():
                    raise CaseError(f"case: no built-in case {body.case!r}")
                data, base = read_case_data(body.case)
            else:
                data, base = body.case, None
            write_uploads(body.files, out / "inputs")
            data = confine_paths(apply_overrides(data, body.overrides), uploads=out / "inputs", shared=s.data / "inputs",
                                 base=base)
            case = build_case(data, base_dir=base)
            motion_from_case(case)  # the motion's files and record are read (and refused) as the run would
            if s.launcher == "local":
                check_resources(case, out, ranks=body.ranks)
            elif s.job_memory:
                check_resources(case, out, ranks=body.ranks, memory=s.job_memory,
                                limit_name="a Slurm job's memory (SLOSH_GATEWAY_JOB_MEMORY)")
        except (CaseError, ValueError) as err:
            shutil.rmtree(out, ignore_errors=True)
            raise HTTPException(bad_status, str(err)) from None
        job = Job(job_id, case.resolved_dict(), case.name, body.ranks, JobState.QUEUED, str(out))
        store.add(job)
        return job

    @jobs.post("", status_code=201, operation_id="submitJob",
               responses={201: {"links": JOB_LINKS}, **problems.responses(400, 401, 403, 413)})
    def submit(body: JobCreate, response: Response, _: Operator) -> JobPublic:
        job = create(body)
        response.headers["Location"] = f"/v1/jobs/{job.id}"
        return public(job, s.viewer_url)

    get_errors = problems.responses(401, 404)

    @jobs.get("", operation_id="listJobs", responses=problems.responses(401))
    def list_jobs(_: Viewer, state: JobState | None = None, limit: Annotated[int, Query(ge=1, le=500)] = 50,
                  offset: Annotated[int, Query(ge=0, le=2**62)] = 0) -> JobList:
        items, total = store.list(state, limit, offset)
        return JobList(jobs=[public(j, s.viewer_url) for j in items], total=total, links=[Link(href="/v1/jobs", rel="self")])

    @jobs.get("/{job_id}", operation_id="getJob", responses=get_errors)
    def get_job(job_id: str, _: Viewer) -> JobPublic:
        return public(find(job_id), s.viewer_url)

    def act(job_id: str, action: Literal["pause", "resume", "cancel"]) -> Job:
        with launcher.lock:
            job = find(job_id)
            if job.state is JobState.QUEUED and launcher.started(job):  # Slurm started it since the last look
                store.update(job_id, state=JobState.RUNNING)
                job = find(job_id)
            try:
                target = after(job.state, action)
            except Conflict as err:
                raise HTTPException(409, {"detail": str(err), "job_status": job.state.value}) from None
            if job.state is JobState.FAILED:  # resume: only what a checkpoint can carry on
                why = resume_refusal(Path(job.out_dir))
                if why is not None:
                    raise HTTPException(409, {"detail": f"cannot resume this failed job: {why}",
                                              "job_status": job.state.value})
                store.update(job_id, state=target, resume=True, reason=None)
                return find(job_id)
            if job.state in (JobState.RUNNING, JobState.PAUSING):
                launcher.command_job(job, "pause" if action == "pause" else "stop")
                if action == "pause":
                    store.update(job_id, state=target)
            else:
                if job.state is JobState.QUEUED:
                    launcher.withdraw(job)
                # the message says this action, not an earlier one's ("pause requested" on a cancelled job)
                store.update(job_id, state=target,
                             reason=None if action == "resume" else f"{action} requested while {job.state.value}")
        return find(job_id)

    def dismiss_job(job_id: str) -> Job:
        """OGC's dismiss: cancel a job that has not ended, then take it off the job list (its
        row stays, hidden, for the launcher to finish the cancel; its files stay on disk)."""
        job = find(job_id)
        if job.state not in FINAL:
            try:
                job = act(job_id, "cancel")
            except HTTPException as err:  # it ended meanwhile
                if err.status_code != 409:
                    raise
        store.update(job_id, dismissed=True)
        return job

    op_errors = problems.responses(401, 403, 404, 409)

    @jobs.post("/{job_id}/pause", operation_id="pauseJob", responses=op_errors)
    def pause(job_id: str, _: Operator) -> JobPublic:
        return public(act(job_id, "pause"), s.viewer_url)

    @jobs.post("/{job_id}/resume", operation_id="resumeJob", responses=op_errors)
    def resume(job_id: str, _: Operator) -> JobPublic:
        return public(act(job_id, "resume"), s.viewer_url)

    @jobs.post("/{job_id}/cancel", operation_id="cancelJob", responses=op_errors)
    def cancel(job_id: str, _: Operator) -> JobPublic:
        return public(act(job_id, "cancel"), s.viewer_url)

    @jobs.get("/{job_id}/impacts", operation_id="getImpacts", responses=get_errors)
    def impacts(job_id: str, _: Viewer, probe: Annotated[str | None, Query(pattern=NO_NUL)] = None,
                min_bar: Annotated[float | None, Query(ge=0, description="P_max at least [bar, ship scale]")] = None,
                limit: Annotated[int, Query(ge=1, le=1000)] = 100, offset: Annotated[int, Query(ge=0, le=2**62)] = 0) -> dict:
        job = find(job_id)
        db = _impact_db(job)
        if not db.exists():
            return {"impacts": [], "total": 0, "note": "no analytics record yet (slosh service analytics)"}
        lam = float(job.case["output"]["report_scale"])
        where, args = [], []
        if probe is not None:
            where.append("probe = ?")
            args.append(probe)
        if min_bar is not None:
            where.append("p_max >= ?")
            args.append(min_bar * 1e5 / lam)
        w = f"WHERE {' AND '.join(where)}" if where else ""
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
            con.row_factory = sqlite3.Row
            total = con.execute(f"SELECT count(*) FROM impacts {w}", args).fetchone()[0]
            rows = [dict(r) for r in con.execute(f"SELECT * FROM impacts {w} ORDER BY seq LIMIT ? OFFSET ?",
                                                 args + [limit, offset])]
        for r in rows:
            r["p_max_bar_ship"] = r["p_max"] * lam / 1e5
        return {"impacts": rows, "total": total, "scale": "simulated SI (s, Pa) + p_max_bar_ship", "report_scale": lam}

    @jobs.get("/{job_id}/stats", operation_id="getStats", responses=get_errors)
    def stats(job_id: str, _: Viewer) -> dict:
        found = job_stats(find(job_id))
        if found is None:
            raise HTTPException(404, "no statistics yet (slosh service analytics)")
        return found

    @jobs.get("/{job_id}/log", operation_id="getLog", responses=get_errors)
    def log(job_id: str, _: Viewer, lines: Annotated[int, Query(ge=1, le=10_000)] = 200) -> dict:
        path = Path(find(job_id).out_dir) / "job.log"
        text = path.read_text(errors="replace").splitlines()[-lines:] if path.exists() else []
        return {"lines": text}

    @jobs.get("/{job_id}/artifacts", operation_id="listArtifacts", responses=get_errors)
    def artifacts(job_id: str, _: Viewer) -> dict:
        out = Path(find(job_id).out_dir)
        files = [p for p in sorted(out.rglob("*")) if p.is_file() and p.name.endswith((".h5", ".json", ".csv", ".md", ".png",
                                                                                        ".mcap", ".sqlite", ".log", ".toml"))]
        return {"artifacts": [{"name": str(p.relative_to(out)), "bytes": p.stat().st_size,
                               "href": f"/v1/jobs/{job_id}/artifacts/{p.relative_to(out)}"} for p in files]}

    @jobs.get("/{job_id}/artifacts/{name:path}", operation_id="getArtifact", responses=get_errors)
    def artifact(job_id: str, name: str, _: Viewer):
        out = Path(find(job_id).out_dir).resolve()
        path = (out / name).resolve()
        if not path.is_relative_to(out) or not path.is_file():
            raise HTTPException(404, f"no artifact {name!r} in job {job_id}")
        return FileResponse(path)

    @jobs.delete("/{job_id}", status_code=204, operation_id="dismissJob", responses=op_errors)
    def dismiss(job_id: str, _: Operator, files: bool = False) -> Response:
        with launcher.lock:
            job = find(job_id)
            if job.state not in FINAL:
                raise HTTPException(409, {"detail": f"cannot dismiss a job that is {job.state.value} (cancel it first, "
                                                    f"or DELETE /jobs/{job_id}, which cancels and dismisses)",
                                          "job_status": job.state.value})
            store.delete(job_id)
            if files:
                shutil.rmtree(job.out_dir, ignore_errors=True)
        return Response(status_code=204)

    app.include_router(cases)
    app.include_router(jobs)
    svc = SimpleNamespace(find=store.get, create=create, act=act, dismiss=dismiss_job, store=store, stats=job_stats,
                          public=lambda job: public(job, s.viewer_url), jobs_page=jobs_page, JobCreate=JobCreate,
                          Viewer=Viewer, Operator=Operator, FINAL=FINAL)
    app.include_router(ogc.router(svc))
    make_doc = app.openapi
    app.openapi = lambda: app.openapi_schema or problems.fix_openapi(make_doc())
    app.state.store, app.state.launcher = store, launcher
    return app
