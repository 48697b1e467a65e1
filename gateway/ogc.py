"""OGC API - Processes - Part 1: Core (OGC 18-062r2) over the gateway's jobs.

One process, ``sloshing``: its inputs are the job request of ``/v1`` (``case``: a built-in
name or an inline case of the case model, ``overrides``, ``ranks``, ``files``), described
from those models; its outputs are the run's statistics (by value) and its files (by
reference: probes.h5, impacts.csv, report.md). Execution is asynchronous only
(``jobControlOptions: [async-execute]``): ``POST /processes/sloshing/execution`` answers 201
with a ``Location`` and the job's statusInfo, with or without ``Prefer: respond-async``.

Job states map onto the Part 1 status enum, slosh's own state riding along as ``slosh.state``:

=========  ==========  ====================================================
slosh      OGC status  why
=========  ==========  ====================================================
queued     accepted    waiting for cores
running    running
pausing    running     still computing up to the checkpoint it will stop at
paused     accepted    stopped at a checkpoint, waiting to be resumed (like queued)
completed  successful
failed     failed
cancelled  dismissed
=========  ==========  ====================================================

Extension: ``POST /jobs/{id}/pause`` and ``POST /jobs/{id}/resume`` (the state table of
gateway/states.py; 409 when the state refuses it). ``DELETE /jobs/{id}`` dismisses: it cancels
a job that has not ended and removes it from the job list (its files stay on disk).
"""

from datetime import datetime, timezone
from functools import partial
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import quote

from fastapi import APIRouter, Header, Query, Request, Response
from pydantic import BaseModel, ConfigDict, Field

from gateway import problems
from gateway.problems import OGC, ProblemError
from solver import __version__
from solver.case import Case
from solver.library import builtin_names
from solver.states import JobState as S

PROCESS = "sloshing"
CONFORMANCE = [f"http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf/{c}"
               for c in ("core", "ogc-process-description", "json", "oas30", "job-list", "dismiss")]
REL = "http://www.opengis.net/def/rel/ogc/1.0/"
STATUS = {S.QUEUED: "accepted", S.RUNNING: "running", S.PAUSING: "running", S.PAUSED: "accepted",
          S.COMPLETED: "successful", S.FAILED: "failed", S.CANCELLED: "dismissed"}
OgcStatus = Literal["accepted", "running", "successful", "failed", "dismissed"]
OUTPUTS = {  # name -> (file in the job directory or None: by value, media type, title)
    "statistics": (None, "application/json", "the final statistics (slosh.v1.Stats): per probe the headline (n, max, "
                                             "P at E = 1 %, 3-hour maximum with its 90 % interval, convergence)"),
    "probes": ("probes.h5", "application/x-hdf5", "probe pressures and tank motion of every step (HDF5)"),
    "impacts": ("analytics/impacts.csv", "text/csv", "every impact (simulated scale SI)"),
    "report": (None, "text/markdown", "the report: provenance, headline, GPD table, figures"),
}


class Link(BaseModel):
    href: str
    rel: str
    type: str | None = None
    title: str | None = None


class Landing(BaseModel):
    title: str
    description: str
    links: list[Link]


class Conformance(BaseModel):
    conformsTo: list[str]


class ProcessSummary(BaseModel):
    id: str
    title: str
    description: str
    version: str
    jobControlOptions: list[Literal["async-execute", "sync-execute", "dismiss"]]
    outputTransmission: list[Literal["value", "reference"]]
    links: list[Link]


class ProcessList(BaseModel):
    processes: list[ProcessSummary]
    links: list[Link]


class Process(ProcessSummary):
    inputs: dict[str, dict[str, Any]]
    outputs: dict[str, dict[str, Any]]


class SloshJob(BaseModel):
    """slosh's own view of the job (an extension of statusInfo)."""

    state: S
    case: str
    ranks: int
    actions: list[Literal["pause", "resume", "cancel"]]
    simulated_time_s: float | None = None
    t_end_s: float | None = None
    steps: int | None = None
    steps_per_s: float | None = None
    eta_s: float | None = None
    impacts: int | None = None
    worst_peak_bar_ship: float | None = None


class StatusInfo(BaseModel):
    processID: str = PROCESS
    type: Literal["process"] = "process"
    jobID: str
    status: OgcStatus
    message: str | None = None
    created: datetime
    finished: datetime | None = None
    updated: datetime
    progress: int | None = Field(None, ge=0, le=100)
    links: list[Link]
    slosh: SloshJob


class JobList(BaseModel):
    jobs: list[StatusInfo]
    numberMatched: int
    links: list[Link]


def execute_model(job_model: type[BaseModel]) -> type[BaseModel]:
    """The execute request of OGC API - Processes with the job request as its ``inputs``."""

    class Execute(BaseModel):
        model_config = ConfigDict(extra="forbid")
        inputs: job_model = Field(description="case (required), overrides, ranks, files: see the process description")
        outputs: dict[str, dict[str, Any]] | None = Field(None, description="accepted and ignored: every output is kept")
        response: Literal["document", "raw"] = "document"
        subscriber: dict[str, Any] | None = Field(None, description="not supported (400): poll the job's status")

    return Execute


def _time(ns: int) -> datetime:
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc)


def _inline(schema: dict) -> dict:
    """A pydantic JSON schema with its ``$defs`` substituted (a process description holds the
    schema as a value, where ``#/$defs/...`` would point at the wrong document)."""
    defs = schema.pop("$defs", {})

    def walk(node):
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return walk({**defs[ref.split("/")[-1]], **{k: v for k, v in node.items() if k != "$ref"}})
            return {k: walk(v) for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(schema)


def process_description(job_model: type[BaseModel], base: str) -> dict:
    """The process, with its inputs generated from the job request and case models."""
    model = job_model.model_json_schema()
    required = set(model.get("required", []))
    inputs = {}
    for name, schema in model["properties"].items():
        schema = dict(schema)
        desc = schema.pop("description", name)
        schema.pop("title", None)
        if name == "case":
            schema = {"oneOf": [{"type": "string", "enum": builtin_names()}, _inline(Case.model_json_schema())]}
        inputs[name] = {"title": name, "description": desc, "schema": schema,
                        "minOccurs": 1 if name in required else 0, "maxOccurs": 1}
    outputs = {name: {"title": name, "description": title,
                      "schema": {"type": "object", "contentMediaType": media} if path is None and media.endswith("json")
                      else {"type": "string", "contentMediaType": media}}
               for name, (path, media, title) in OUTPUTS.items()}
    return {**summary(base).model_dump(), "inputs": inputs, "outputs": outputs}


def summary(base: str) -> ProcessSummary:
    return ProcessSummary(
        id=PROCESS, title="SPH sloshing run",
        description="A Riemann-SPH simulation of sloshing in a tank under a ship motion, with the impact statistics "
                    "(Peak-Over-Threshold, GPD) of every wall pressure probe.",
        version=__version__, jobControlOptions=["async-execute", "dismiss"], outputTransmission=["value", "reference"],
        links=[Link(href=f"{base}/processes/{PROCESS}", rel="self", type="application/json"),
               Link(href=f"{base}/processes/{PROCESS}/execution", rel=REL + "execute", type="application/json")])


def router(svc) -> APIRouter:
    """The OGC routes over ``svc`` (the gateway's one job implementation: ``find``, ``create``,
    ``act``, ``dismiss``, ``public``, ``stats``, ``store``, and the ``Viewer``/``Operator``
    dependencies)."""
    r = APIRouter(tags=["OGC API - Processes"])
    Viewer, Operator = svc.Viewer, svc.Operator
    # absent fields are left out (statusInfo's "finished" before the end), never sent as null
    get, post, delete = (partial(m, response_model_exclude_none=True) for m in (r.get, r.post, r.delete))
    Execute = execute_model(svc.JobCreate)
    auth = problems.responses(401)
    op_auth = problems.responses(401, 403)

    def base(request: Request) -> str:
        return str(request.base_url).rstrip("/")

    def known(process_id: str) -> None:
        if process_id != PROCESS:
            raise ProblemError(404, f"no process {process_id!r} (there is {PROCESS!r})", type=OGC + "no-such-process")

    def find(job_id: str):
        job = svc.find(job_id)
        if job is None:
            raise ProblemError(404, f"no job {job_id!r}", type=OGC + "no-such-job")
        return job

    def status_info(job, b: str) -> StatusInfo:
        p = svc.public(job)
        links = [Link(href=f"{b}/jobs/{job.id}", rel="self", type="application/json"),
                 Link(href=f"{b}/v1/jobs/{job.id}", rel="alternate", type="application/json", title="the /v1 view")]
        if job.state is S.COMPLETED:
            links.append(Link(href=f"{b}/jobs/{job.id}/results", rel=REL + "results", type="application/json"))
        for a in p.actions:
            if a != "cancel":
                links.append(Link(href=f"{b}/jobs/{job.id}/{a}", rel=a, title=f"POST to {a} (slosh extension)"))
        links += [Link(href=lk.href, rel=lk.rel) for lk in p.links if lk.rel == "viewer"]
        pr = p.progress
        return StatusInfo(
            jobID=job.id, status=STATUS[job.state], message=job.reason, created=_time(job.created_ns),
            updated=_time(job.updated_ns), finished=_time(job.updated_ns) if job.state in svc.FINAL else None,
            progress=100 if job.state is S.COMPLETED else (min(100, int(pr.fraction * 100)) if pr else 0),
            links=links,
            slosh=SloshJob(state=job.state, case=job.case_name, ranks=job.ranks, actions=p.actions,
                           simulated_time_s=pr.time if pr else None, t_end_s=pr.t_end if pr else None,
                           steps=pr.steps if pr else None, steps_per_s=pr.steps_per_s if pr else None,
                           eta_s=pr.eta_s if pr else None, impacts=p.impacts, worst_peak_bar_ship=p.worst_peak_bar_ship))

    @get("/", operation_id="getLandingPage", response_model=Landing,
           responses={200: {"content": {"text/html": {}}, "description": "the landing page (JSON), or the jobs page "
                                                                             "(HTML) for a browser or ?f=html"}})
    def landing(request: Request, f: Literal["json", "html"] | None = None):
        """The landing page: JSON for API clients, the jobs page for a browser (``Accept: text/html``) or ``?f=html``."""
        if f == "html" or (f is None and "text/html" in request.headers.get("accept", "")):
            return svc.jobs_page()
        b = base(request)
        return Landing(
            title="slosh gateway", description="Long-time SPH sloshing runs as a service (OGC API - Processes)",
            links=[Link(href=f"{b}/", rel="self", type="application/json"),
                   Link(href=f"{b}/?f=html", rel="alternate", type="text/html", title="the jobs page"),
                   Link(href=f"{b}/openapi.json", rel="service-desc", type="application/vnd.oai.openapi+json;version=3.0"),
                   Link(href=f"{b}/docs", rel="service-doc", type="text/html"),
                   Link(href=f"{b}/conformance", rel=REL + "conformance", type="application/json"),
                   Link(href=f"{b}/processes", rel=REL + "processes", type="application/json"),
                   Link(href=f"{b}/jobs", rel=REL + "job-list", type="application/json")])

    @get("/conformance", operation_id="getConformance")
    def conformance() -> Conformance:
        return Conformance(conformsTo=CONFORMANCE)

    @get("/processes", operation_id="getProcesses", responses=auth)
    def processes(request: Request, _: Viewer) -> ProcessList:
        b = base(request)
        return ProcessList(processes=[summary(b)], links=[Link(href=f"{b}/processes", rel="self", type="application/json")])

    @get("/processes/{process_id}", operation_id="getProcessDescription", response_model=Process,
           responses={**auth, **problems.responses(404)})
    def process(process_id: str, request: Request, _: Viewer) -> dict:
        known(process_id)
        return process_description(svc.JobCreate, base(request))

    @post("/processes/{process_id}/execution", operation_id="execute", status_code=201,
            responses={**op_auth, **problems.responses(400, 404, 413),
                       201: {"description": "the job was created: its status is at Location",
                             "headers": {"Location": {"schema": {"type": "string"}, "description": "the job's status"},
                                         "Preference-Applied": {"schema": {"type": "string"}}}}})
    def execute(process_id: str, body: Execute, request: Request, response: Response, _: Operator,
                prefer: Annotated[str | None, Header(description="respond-async (the only mode: it may be left out)")] = None
                ) -> StatusInfo:
        """Run the process asynchronously (the only mode: a run takes minutes to weeks)."""
        known(process_id)
        if body.subscriber is not None:
            raise ProblemError(400, "subscriber: callbacks are not supported; poll the job's status")
        job = svc.create(body.inputs, bad_status=400)
        b = base(request)
        response.headers["Location"] = f"{b}/jobs/{job.id}"
        response.headers["Preference-Applied"] = "respond-async"
        return status_info(job, b)

    @get("/jobs", operation_id="getJobs", responses={**auth, **problems.responses(400)})
    def jobs(request: Request, _: Viewer,
             status: Annotated[list[OgcStatus] | None, Query(description="only jobs in these states")] = None,
             processID: Annotated[list[Annotated[str, Field(min_length=1, pattern=r"^[^\x00]*$")]] | None, Query()] = None,
             limit: Annotated[int, Query(ge=1, le=500)] = 50, offset: Annotated[int, Query(ge=0, le=2**62)] = 0) -> JobList:
        b = base(request)
        states = [s for s, o in STATUS.items() if o in status] if status else None
        items, total = ([], 0) if processID and PROCESS not in processID else svc.store.list(states, limit, offset)
        q = "".join(f"&status={s}" for s in status or []) + "".join(f"&processID={quote(p)}" for p in processID or [])
        links = [Link(href=f"{b}/jobs?limit={limit}&offset={offset}{q}", rel="self", type="application/json")]
        if offset + limit < total:
            links.append(Link(href=f"{b}/jobs?limit={limit}&offset={offset + limit}{q}", rel="next", type="application/json"))
        if offset > 0:
            links.append(Link(href=f"{b}/jobs?limit={limit}&offset={max(0, offset - limit)}{q}", rel="prev",
                              type="application/json"))
        return JobList(jobs=[status_info(j, b) for j in items], numberMatched=total, links=links)

    @get("/jobs/{job_id}", operation_id="getStatus", responses={**auth, **problems.responses(404)})
    def job_status(job_id: str, request: Request, _: Viewer) -> StatusInfo:
        return status_info(find(job_id), base(request))

    @delete("/jobs/{job_id}", operation_id="dismiss", responses={**op_auth, **problems.responses(404)})
    def dismiss(job_id: str, request: Request, _: Operator) -> StatusInfo:
        """Dismiss the job: cancel it if it has not ended, and remove it from the job list."""
        find(job_id)
        job = svc.dismiss(job_id)
        info = status_info(job, base(request))
        info.status = "dismissed"
        info.links = [lk for lk in info.links if lk.rel not in ("self", "alternate", "pause", "resume")]
        return info

    def acting(action: str):
        def _act(job_id: str, request: Request, _: Operator) -> StatusInfo:
            find(job_id)
            return status_info(svc.act(job_id, action), base(request))

        _act.__doc__ = f"{action.capitalize()} the job (a slosh extension of OGC API - Processes; see the state table)."
        return _act

    for action in ("pause", "resume"):
        post(f"/jobs/{{job_id}}/{action}", operation_id=f"{action}Status", name=f"ogc_{action}",
               responses={**op_auth, **problems.responses(404, 409)})(acting(action))

    @get("/jobs/{job_id}/results", operation_id="getResult", responses={**auth, **problems.responses(404, 409)})
    def results(job_id: str, request: Request, _: Viewer) -> dict[str, Any]:
        """The outputs of a successful job: ``statistics`` by value, the files by reference."""
        job = find(job_id)
        if job.state is not S.COMPLETED:
            if job.state in (S.FAILED, S.CANCELLED):
                raise ProblemError(409, f"job {job_id} is {job.state.value} ({job.reason or 'no reason recorded'}): it has "
                                   f"no results; what it wrote is under /v1/jobs/{job_id}/artifacts",
                                   job_status=job.state.value)
            raise ProblemError(404, f"job {job_id} is {job.state.value}: its results are not ready",
                               type=OGC + "result-not-ready", job_status=job.state.value)
        b, out = base(request), Path(job.out_dir)
        stats = svc.stats(job)
        res: dict[str, Any] = {}
        if stats is not None:
            res["statistics"] = {"value": stats, "mediaType": "application/json"}
        report = (stats or {}).get("report")
        files = {name: path for name, (path, _m, _t) in OUTPUTS.items() if path}
        if report:
            files["report"] = f"analytics/{report}"
        for name, path in files.items():
            if (out / path).is_file():
                res[name] = {"href": f"{b}/v1/jobs/{job_id}/artifacts/{path}", "type": OUTPUTS[name][1], "rel": "related"}
        return res

    return r


__all__ = ["router", "STATUS", "PROCESS", "CONFORMANCE"]
