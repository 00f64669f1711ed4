"""The REST API (FastAPI) of the planning service; the Zenoh node runs in its lifespan.

Routes: `GET /healthz`, `GET /v1/defaults`, `POST /v1/plan`, `POST /v1/sessions`,
`POST /v1/sessions/{id}/plan`, `GET /v1/sessions/{id}`, `DELETE /v1/sessions/{id}`
(CONTRACTS.md). Errors are `{"status", "detail", "field", "errors"}` documents.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Annotated, Any, TypeVar

from fastapi import Depends, FastAPI, Path, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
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
)
from service.settings import Settings

log = logging.getLogger("hopeplan.service")

ERRORS: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorOut, "description": text} for code, text in (
        (404, "Unknown or expired session"), (409, "Observation not newer than the last"),
        (413, "Body over the size limit"), (422, "Invalid input; `field` names it"),
        (503, "Session table full, or the service is stopping"))
}


def _json(body: bytes, status: int = 200) -> Response:
    return Response(content=body, status_code=status, media_type="application/json")


def _error(status: int, field: str, message: str) -> JSONResponse:
    return JSONResponse({"status": status, "detail": f"{field}: {message}", "field": field,
                         "errors": [{"field": field, "message": message}]}, status_code=status)


class BodyLimit:
    """413 (an error document) for a body over the limit: at once for a declared
    `content-length`, else as soon as the streamed body grows past it."""

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        self.app = app
        self.limit = max_body_bytes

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
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise StarletteHTTPException(413)
            return message

        await self.app(scope, limited, send)


M = TypeVar("M", bound=BaseModel)


async def parse_body(request: Request, model: type[M]) -> M:
    """The body as `model`, parsed and validated in one pass by pydantic's JSON parser (FastAPI's
    own body handling cost milliseconds per plan); errors never echo the input."""
    try:
        return model.model_validate_json(await request.body() or b"null")
    except ValidationError as exc:
        raise from_validation(list(exc.errors(include_input=False))) from None


def json_body(model: type[BaseModel]) -> dict[str, Any]:
    """OpenAPI of a body that `parse_body` reads (its schema is added by `_document_bodies`)."""
    return {"requestBody": {"required": True, "content": {"application/json": {
        "schema": {"$ref": f"#/components/schemas/{model.__name__}"}}}}}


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
SessionId = Annotated[str, Path(alias="id", max_length=256)]


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app; its lifespan starts the planning workers and (if enabled) the Zenoh node."""
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        service = PlanningService(settings)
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

    app.add_middleware(BodyLimit, max_body_bytes=settings.max_body_bytes)

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError) -> JSONResponse:
        return JSONResponse(exc.to_dict(), status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # Never echo the input: it may hold NaN, which cannot be encoded.
        err = from_validation(list(exc.errors()))
        return JSONResponse(err.to_dict(), status_code=err.status)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        field = "body" if exc.status_code == 413 else "path"
        message = {413: f"is larger than {settings.max_body_bytes} bytes"}.get(
            exc.status_code, str(exc.detail))
        response = _error(exc.status_code, field, message)
        if exc.headers:
            response.headers.update(exc.headers)
        return response

    @app.get("/healthz", response_model=Health, tags=["service"])
    async def healthz() -> dict[str, str]:
        return {"status": "ok", "version": planner.__version__}

    @app.get("/v1/defaults", tags=["planning"], summary="The default planner configuration")
    async def defaults() -> dict[str, Any]:
        return PlannerConfig().to_dict()

    @app.post("/v1/plan", response_model=PlanOut, tags=["planning"],
              summary="Plan once (stateless)", openapi_extra=json_body(PlanRequest))
    async def plan(request: Request, service: Service) -> Response:
        req = await parse_body(request, PlanRequest)
        return _json(await asyncio.wrap_future(service.plan(req)))

    @app.post("/v1/sessions", status_code=201, response_model=SessionOut, tags=["sessions"],
              summary="Open a session that tracks hidden participants between observations",
              openapi_extra=json_body(SessionCreate))
    async def create_session(request: Request, service: Service) -> JSONResponse:
        req = await parse_body(request, SessionCreate)
        return JSONResponse(await asyncio.wrap_future(service.create_session(req)),
                            status_code=201)

    @app.post("/v1/sessions/{id}/plan", response_model=PlanOut, tags=["sessions"],
              summary="Plan from the session's next observation (t must increase)",
              openapi_extra=json_body(ObservationIn))
    async def session_plan(sid: SessionId, request: Request, service: Service) -> Response:
        obs = await parse_body(request, ObservationIn)
        return _json(await asyncio.wrap_future(service.session_plan(sid, obs)))

    @app.get("/v1/sessions/{id}", response_model=SessionInfo, tags=["sessions"],
             summary="A session's configuration, last t and hidden set")
    async def session_info(sid: SessionId, service: Service) -> dict[str, Any]:
        return service.session_info(sid)

    @app.delete("/v1/sessions/{id}", status_code=204, tags=["sessions"])
    async def delete_session(sid: SessionId, service: Service) -> Response:
        service.delete_session(sid)
        return Response(status_code=204)

    _document_bodies(app, (PlanRequest, SessionCreate, ObservationIn))
    return app
