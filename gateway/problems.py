"""Errors as RFC 9457 problem details (``application/problem+json``), for every error the
gateway returns: its own (404, 409, ...), FastAPI's request validation, the size and NUL
guards of the middleware, and Starlette's 404/405 of unknown paths and methods.

A problem is ``type``, ``title``, ``status``, ``detail`` (always a string: one sentence a
person can act on) and ``instance`` (the request path), plus extension members: ``job_status``
(the job's state when a state refuses an action), ``errors`` (the validation errors as
``{loc, msg, type}``). The OGC API - Processes routes use that standard's exception type URIs
(``no-such-job``, ``no-such-process``, ``result-not-ready``).
"""

from __future__ import annotations

from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

MEDIA = "application/problem+json"
OGC = "http://www.opengis.net/def/exceptions/ogcapi-processes-1/1.0/"


class ValidationItem(BaseModel):
    loc: list[str | int]
    msg: str
    type: str


class Problem(BaseModel):
    """RFC 9457 problem details."""

    model_config = ConfigDict(extra="allow")
    type: str = Field("about:blank", description="a URI naming the kind of problem")
    title: str = Field(description="the HTTP status phrase, or the OGC exception's title")
    status: int = Field(description="the HTTP status code")
    detail: str = Field(description="what is wrong, and what to do about it")
    instance: str | None = Field(None, description="the request path")
    job_status: str | None = Field(None, description="the job's state, when that state refused the request")
    errors: list[ValidationItem] | None = Field(None, description="the validation errors (422 and 400)")


class ProblemError(Exception):
    """An error the handlers send as a problem (``HTTPException`` is one too, with type about:blank)."""

    def __init__(self, status: int, detail: str, *, type: str = "about:blank", headers: dict | None = None, **extra):
        super().__init__(detail)
        self.status, self.detail, self.type, self.headers, self.extra = status, detail, type, headers, extra


def problem(request_path: str | None, status: int, detail: str, *, type: str = "about:blank",
            headers: dict | None = None, **extra) -> JSONResponse:
    body = {"type": type, "title": HTTPStatus(status).phrase, "status": status, "detail": detail}
    if request_path is not None:
        body["instance"] = request_path
    body.update({k: v for k, v in extra.items() if v is not None})
    return JSONResponse(body, status_code=status, media_type=MEDIA, headers=headers)


def _text(detail) -> tuple[str, dict]:
    """An HTTPException's detail as (sentence, extension members): a dict carries both."""
    if isinstance(detail, dict):
        extra = {k: v for k, v in detail.items() if k != "detail"}
        return str(detail.get("detail", "")), extra
    return str(detail), {}


def _allowed(request: Request) -> list[str]:
    """The methods of every route that matches the request's path."""
    methods: set[str] = set()
    for route in request.app.router.routes:
        match, _ = route.matches(request.scope)
        if match is not Match.NONE:
            methods |= set(getattr(route, "methods", None) or ())
    return sorted(methods)


def _loc(loc) -> str:
    return ".".join(str(p) for p in loc)


def install(app: FastAPI, *, bad_request_prefixes: tuple[str, ...] = ()) -> None:
    """Every error of ``app`` as a problem. A request that does not validate is a 422, or a
    400 under ``bad_request_prefixes`` (OGC API - Processes: an invalid execute request is a 400)."""

    @app.exception_handler(ProblemError)
    async def _own(request: Request, exc: ProblemError):
        return problem(request.url.path, exc.status, exc.detail, type=exc.type, headers=exc.headers, **exc.extra)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        text, extra = _text(exc.detail)
        if exc.status_code == 404 and text == "Not Found":
            text = f"no resource at {request.url.path} (the API is described at /openapi.json)"
        headers = getattr(exc, "headers", None)
        if exc.status_code == 405 and text == "Method Not Allowed":
            allow = _allowed(request)
            text = f"{request.method} is not allowed on {request.url.path} (allowed: {', '.join(allow)})"
            headers = {**(headers or {}), "Allow": ", ".join(allow)}  # every route of the path, not only the first
        return problem(request.url.path, exc.status_code, text, headers=headers, **extra)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        items = [{"loc": [p if isinstance(p, int) else str(p) for p in e.get("loc", ())], "msg": str(e.get("msg", "")),
                  "type": str(e.get("type", ""))} for e in exc.errors()]
        text = "; ".join(f"{_loc(i['loc'])}: {i['msg']}" for i in items[:5]) or "the request is not valid"
        if len(items) > 5:
            text += f"; and {len(items) - 5} more"
        status = 400 if request.url.path.startswith(bad_request_prefixes) and bad_request_prefixes else 422
        return problem(request.url.path, status, text, errors=items)


#: the error statuses the gateway documents, each sent as a problem
ERRORS = {400: "the request is not valid", 401: "no bearer token, or an unknown one", 403: "the token's role may not do this",
          404: "no such resource", 409: "the job's state refuses this", 410: "gone", 413: "the request body is too large",
          422: "the request is not valid"}


def responses(*codes: int) -> dict:
    """The OpenAPI ``responses`` entries of these error statuses, each a problem."""
    return {c: {"model": Problem, "description": ERRORS.get(c, HTTPStatus(c).phrase),
                "content": {MEDIA: {"schema": {"$ref": "#/components/schemas/Problem"}}}} for c in codes}


def fix_openapi(doc: dict) -> dict:
    """FastAPI documents its validation errors as ``HTTPValidationError`` under
    application/json; the app sends a problem under application/problem+json."""
    for path in doc.get("paths", {}).values():
        for op in path.values():
            for code, resp in op.get("responses", {}).items():
                if code.isdigit() and int(code) in ERRORS:
                    resp["content"] = {MEDIA: {"schema": {"$ref": "#/components/schemas/Problem"}}}
    schemas = doc.get("components", {}).get("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    return doc
