"""The REST API (FastAPI) of the planning service; the Zenoh node runs in its lifespan.

Routes: `GET /healthz`, `GET /v1/defaults`, `POST /v1/plan`, `POST /v1/sessions`,
`POST /v1/sessions/{id}/plan`, `GET /v1/sessions/{id}`, `DELETE /v1/sessions/{id}`
(CONTRACTS.md). Errors are `{"status", "detail", "field", "errors"}` documents.

The two planning routes are answered by `PlanRoutes`, a middleware ahead of FastAPI's routing
(per-request cost, see its doc); FastAPI documents them and serves everything else.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Annotated, Any, TypeVar

from fastapi import Depends, FastAPI, Path, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from pydantic import BaseModel, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

import planner
from planner import PlannerConfig
from service.core import PlanningService
from service.errors import ServiceError, from_validation
from service.schemas import (
    ErrorOut,
    Health,
    ObservationIn,
    PlanOut,
    PlanRequest,
    SessionCreate,
    SessionInfo,
    SessionOut,
    StatusOut,
)
from service.settings import Settings

log = logging.getLogger("hopeplan.service")

ERRORS: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorOut, "description": text}
    for code, text in (
        (404, "Unknown or expired session"),
        (408, "Request body not received in time"),
        (409, "Observation not newer than the last"),
        (413, "Body over the size limit"),
        (422, "Invalid input; `field` names it"),
        (500, "A defect (logged)"),
        (
            503,
            "Session table full, no capacity for another real-time session, a session not set "
            "up in time (these with Retry-After), or the service stopping",
        ),
    )
}


def _json(body: bytes, status: int = 200) -> Response:
    return Response(content=body, status_code=status, media_type="application/json")


def _error(status: int, field: str, message: str) -> JSONResponse:
    return JSONResponse(
        {
            "status": status,
            "detail": f"{field}: {message}",
            "field": field,
            "errors": [{"field": field, "message": message}],
        },
        status_code=status,
    )


class ClientGone:
    """A client that disconnects before its body is complete is one INFO line, not a
    traceback: there is no one left to answer."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await self.app(scope, receive, send)
        except ClientDisconnect:
            client = scope.get("client") or ("?", 0)
            log.info(
                "client %s:%s left before its request body was complete (%s %s)",
                *client,
                scope.get("method", ""),
                scope.get("path", ""),
            )


class BodyLimit:
    """413 (an error document) for a body over the limit: at once for a declared
    `content-length`, else as soon as the streamed body grows past it; 408 for a body whose
    next part takes longer than `body_timeout` seconds to arrive."""

    def __init__(self, app: ASGIApp, max_body_bytes: int, body_timeout: float = 10.0) -> None:
        self.app = app
        self.limit = max_body_bytes
        self.timeout = body_timeout

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length" and value.isdigit() and int(value) > self.limit:
                response = _error(413, "body", f"is larger than {self.limit} bytes")
                response.headers["connection"] = "close"
                await response(scope, receive, send)
                return
        seen, complete = 0, False

        async def limited() -> Message:
            nonlocal seen, complete
            if complete:  # after the body: waiting for a disconnect has no limit
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), self.timeout)
            except TimeoutError:
                raise StarletteHTTPException(408) from None
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                if seen > self.limit:
                    raise StarletteHTTPException(413)
            return message

        await self.app(scope, limited, send)


M = TypeVar("M", bound=BaseModel)


def parse(body: bytes, model: type[M]) -> M:
    """The body as `model`, parsed and validated in one pass by pydantic's JSON parser (FastAPI's
    own body handling cost milliseconds per plan); errors never echo the input."""
    try:
        return model.model_validate_json(body or b"null")
    except ValidationError as exc:
        raise from_validation(list(exc.errors(include_input=False))) from None


async def parse_body(request: Request, model: type[M]) -> M:
    return parse(await request.body(), model)


async def plan_once(service: PlanningService, body: bytes) -> bytes:
    """`POST /v1/plan`: the PLAN document (raises ServiceError)."""
    return await asyncio.wrap_future(service.plan(parse(body, PlanRequest)))


async def plan_session(service: PlanningService, sid: str, body: bytes) -> bytes:
    """`POST /v1/sessions/{id}/plan`: the PLAN document (raises ServiceError)."""
    return await asyncio.wrap_future(service.session_plan(sid, parse(body, ObservationIn)))


MAX_ID = 256  # characters of a session id in a path (longer: 422, from FastAPI's validation)


class PlanRoutes:
    """The two planning routes, served before FastAPI's routing and dependency machinery.

    Measured on 2 cores, a plan's round trip spent 0.75 ms between the ASGI entry and the
    route function, and more in the teardown after it: a third of the service's own share.
    Here the same functions (`plan_once`, `plan_session`) answer the same requests with the
    same documents; anything else (other methods, odd paths, ids too long) goes on to FastAPI,
    which also documents these routes. `BodyLimit` stays outside: a body over the limit is
    413 before or while it is read.
    """

    def __init__(self, app: ASGIApp, owner: FastAPI, max_body_bytes: int) -> None:
        self.app = app
        self.owner = owner
        self.limit = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "") if scope["type"] == "http" else ""
        sid = None
        if path.startswith("/v1/sessions/") and path.endswith("/plan"):
            sid = path[len("/v1/sessions/") : -len("/plan")]
            if not 0 < len(sid) <= MAX_ID or "/" in sid:
                sid = None
        if scope.get("method") != "POST" or (path != "/v1/plan" and sid is None):
            await self.app(scope, receive, send)
            return
        try:
            body = await _read_body(receive)
            service: PlanningService = self.owner.state.service
            if sid is None:
                response: Response = _json(await plan_once(service, body))
            else:
                response = _json(await plan_session(service, sid, body))
        except ServiceError as exc:
            response = error_response(exc)
        except StarletteHTTPException as exc:  # from BodyLimit, as the body grew past it
            response = http_error_response(exc, self.limit)
        except ClientDisconnect:
            raise
        except Exception:  # a defect: logged once, answered with the error document
            log.exception("planning request failed")
            response = _error(500, "service", "internal error (logged)")
        await response(scope, receive, send)


async def _read_body(receive: Receive) -> bytes:
    """The whole body; a client gone before its end raises `ClientDisconnect` (nothing is
    planned), as `Request.body` does."""
    chunks = []
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            raise ClientDisconnect()
        chunks.append(message.get("body", b""))
        if not message.get("more_body", False):
            break
    return b"".join(chunks)


def error_response(exc: ServiceError) -> JSONResponse:
    """The error document, with `Retry-After` where the service says when to try again."""
    response = JSONResponse(exc.to_dict(), status_code=exc.status)
    if exc.retry_after is not None:
        response.headers["retry-after"] = str(math.ceil(exc.retry_after))
    return response


def http_error_response(exc: StarletteHTTPException, max_body_bytes: int) -> Response:
    """The error document of an HTTP error (413 a body over the limit; else path errors)."""
    field = "body" if exc.status_code in (408, 413) else "path"
    message = {
        408: "was not received in time (the connection is closed)",
        413: f"is larger than {max_body_bytes} bytes",
    }.get(exc.status_code, str(exc.detail))
    response = _error(exc.status_code, field, message)
    if exc.status_code == 408:
        response.headers["connection"] = "close"
    if exc.headers:
        response.headers.update(exc.headers)
    return response


def allowed_methods(app: FastAPI, scope: Scope) -> list[str]:
    """Every method of every route whose path matches the request's (what `Allow` lists)."""
    methods: set[str] = set()
    for route in app.router.routes:
        if isinstance(route, APIRoute) and route.path_regex.match(scope.get("path", "")):
            methods |= route.methods or set()
    return sorted(methods)


def json_body(model: type[BaseModel]) -> dict[str, Any]:
    """OpenAPI of a body that `parse_body` reads (its schema is added by `_document_bodies`)."""
    return {
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}
            },
        }
    }


def _document_bodies(app: FastAPI, models: tuple[type[BaseModel], ...]) -> None:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = FastAPI.openapi(app)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in models:
            doc = model.model_json_schema(ref_template="#/components/schemas/{model}")
            for name, sub in doc.pop("$defs", {}).items():
                components.setdefault(name, sub)
            components[model.__name__] = doc
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


def get_service(request: Request) -> PlanningService:
    return request.app.state.service


Service = Annotated[PlanningService, Depends(get_service)]
# Any id is looked up: one that cannot exist is simply unknown (404), as the contract says.
SessionId = Annotated[str, Path(alias="id", max_length=MAX_ID)]


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app; its lifespan starts the planning workers and (if enabled) the Zenoh node."""
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        service = PlanningService(settings)
        service.pool.use_loop(asyncio.get_running_loop())  # results read where REST awaits
        await asyncio.to_thread(service.start)
        node = None
        try:
            if settings.zenoh_enabled:
                from service.zenoh_node import ZenohNode

                node = ZenohNode(service, settings)
                await asyncio.to_thread(node.start)
            app.state.service = service
            yield
        finally:
            if node is not None:
                await asyncio.to_thread(node.close)
            await asyncio.to_thread(service.close)

    app = FastAPI(
        title="hopeplan",
        version=planner.__version__,
        summary="Occlusion-aware longitudinal motion planning: hope for the best, "
        "prepare for the worst.",
        lifespan=lifespan,
        responses=ERRORS,
    )

    app.add_middleware(PlanRoutes, owner=app, max_body_bytes=settings.max_body_bytes)
    app.add_middleware(  # outside PlanRoutes
        BodyLimit, max_body_bytes=settings.max_body_bytes, body_timeout=settings.body_timeout_s
    )
    app.add_middleware(ClientGone)  # outermost of ours

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError) -> JSONResponse:
        return error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # Never echo the input: it may hold NaN, which cannot be encoded.
        err = from_validation(list(exc.errors()))
        return JSONResponse(err.to_dict(), status_code=err.status)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        response = http_error_response(exc, settings.max_body_bytes)
        if exc.status_code == 405:  # Starlette names the first route's methods only
            response.headers["allow"] = ", ".join(allowed_methods(app, request.scope))
        return response

    @app.get("/healthz", response_model=Health, tags=["service"])
    async def healthz() -> dict[str, str]:
        return {"status": "ok", "version": planner.__version__}

    @app.get(
        "/v1/status",
        response_model=StatusOut,
        tags=["service"],
        summary="Load: sessions, plans per second by outcome, plan cost, utilisation",
    )
    async def status(service: Service) -> dict[str, Any]:
        return service.status()

    @app.get("/v1/defaults", tags=["planning"], summary="The default planner configuration")
    async def defaults() -> dict[str, Any]:
        return PlannerConfig().to_dict()

    @app.post(
        "/v1/plan",
        response_model=PlanOut,
        tags=["planning"],
        summary="Plan once (stateless)",
        openapi_extra=json_body(PlanRequest),
    )
    async def plan(request: Request, service: Service) -> Response:  # served by PlanRoutes
        return _json(await plan_once(service, await request.body()))

    @app.post(
        "/v1/sessions",
        status_code=201,
        response_model=SessionOut,
        tags=["sessions"],
        summary="Open a session that tracks hidden participants between observations",
        openapi_extra=json_body(SessionCreate),
    )
    async def create_session(request: Request, service: Service) -> JSONResponse:
        req = await parse_body(request, SessionCreate)
        return JSONResponse(await asyncio.wrap_future(service.create_session(req)), status_code=201)

    @app.post(
        "/v1/sessions/{id}/plan",
        response_model=PlanOut,
        tags=["sessions"],
        summary="Plan from the session's next observation (t must increase)",
        openapi_extra=json_body(ObservationIn),
    )
    async def session_plan(sid: SessionId, request: Request, service: Service) -> Response:
        return _json(await plan_session(service, sid, await request.body()))  # see PlanRoutes

    @app.get(
        "/v1/sessions/{id}",
        response_model=SessionInfo,
        tags=["sessions"],
        summary="A session's configuration, last t and hidden set",
    )
    async def session_info(sid: SessionId, service: Service) -> dict[str, Any]:
        return service.session_info(sid)

    @app.delete("/v1/sessions/{id}", status_code=204, tags=["sessions"])
    async def delete_session(sid: SessionId, service: Service) -> Response:
        service.delete_session(sid)
        return Response(status_code=204)

    _document_bodies(app, (PlanRequest, SessionCreate, ObservationIn))
    return app
