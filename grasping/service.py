"""A local grasp service (FastAPI on uvicorn): depth image in, grasps out (``grasping serve``).

Endpoints: ``POST /v1/grasps`` takes either ``multipart/form-data`` (file parts ``depth``, optional ``mask``
and ``rgb``; text parts ``intrinsics`` and optional ``options``, each a JSON object) or ``application/json``
(:class:`GraspRequest`: the same files base64-encoded) and answers the :mod:`grasping.api` document;
``GET /v1/health``; ``GET /v1/model`` (generator, checkpoint hash and config, gripper, schema, limits). The
OpenAPI page is ``/docs``.

One generator is loaded once; requests run one at a time in arrival order (a queue of at most
``max_queue`` waiting; more get 503). A request whose answer is not ready within ``time_budget_s`` of its
arrival gets 504 (a computation already started finishes before the next one starts). Bodies over
``max_request_bytes`` get 413. Malformed requests get 4xx with ``{"detail": "<field>: <what was
expected>", "field": "<field>"}``; the server keeps serving.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import json
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.datastructures import UploadFile

from grasping.api import GRIPPER, SCHEMA, PredictOptions, checked_options, document, predict_bytes
from grasping.camera import InputError, Intrinsics

FILE_PARTS = ("depth", "mask", "rgb")
TEXT_PARTS = ("intrinsics", "options")


@dataclass(frozen=True)
class ServiceConfig:
    """Limits of the service: body size (bytes), time from arrival to answer (s), requests waiting."""

    max_request_bytes: int = 64 * 2**20
    time_budget_s: float = 60.0
    max_queue: int = 32

    def __post_init__(self) -> None:
        if not 1024 <= self.max_request_bytes <= 2**31:
            raise ValueError(f"max_request_bytes must be in [1024, 2**31], got {self.max_request_bytes}")
        if not 0 < self.time_budget_s <= 3600:
            raise ValueError(f"time_budget_s must be in (0, 3600] s, got {self.time_budget_s}")
        if not 1 <= self.max_queue <= 10000:
            raise ValueError(f"max_queue must be in [1, 10000], got {self.max_queue}")


class IntrinsicsModel(BaseModel):
    """Pinhole intrinsics (pixels); ``K`` (3x3) may replace fx, fy, cx, cy."""

    fx: float | None = Field(None, gt=0)
    fy: float | None = Field(None, gt=0)
    cx: float | None = None
    cy: float | None = None
    width: int | None = None
    height: int | None = None
    K: list[list[float]] | None = None


class GraspRequest(BaseModel):
    """The JSON form of a request; files are base64 of their bytes."""

    depth: str = Field(description="Base64 of a 16-bit PNG (millimetres unless options.depth_scale) or a .npy.")
    intrinsics: IntrinsicsModel
    mask: str | None = Field(None, description="Base64 of a single-channel PNG or integer .npy, 0 = background.")
    rgb: str | None = Field(None, description="Base64 of a PNG or JPEG of the depth image's size.")
    options: PredictOptions | None = None


class GraspOut(BaseModel):
    X_CG: list[list[float]] = Field(description="Hand pose in the camera frame, 4x4, metres.")
    X_BG: list[list[float]] | None = Field(description="Hand pose in the base frame (when X_BC was given).")
    width: float = Field(description="Contact width, m.")
    opening: float = Field(description="Opening to command, m (width + command margin, at most 0.08).")
    score: float
    contact_C: list[float] = Field(description="Contact point in C, m.")
    segment_id: int = Field(description="Mask id of the grasped object, -1 = none.")


class GripperInfo(BaseModel):
    name: str
    approach_axis: str
    closing_axis: str
    tcp_offset_m: float
    max_opening_m: float
    command_margin_m: float


class GraspsResponse(BaseModel):
    schema_: str = Field(alias="schema")
    frame: str
    generator: str
    model: dict | None
    gripper: GripperInfo
    seed: int
    n_points: int
    n_segments: int
    X_BC: list[list[float]] | None
    grasps: list[GraspOut]
    timing_s: dict[str, float]


class ErrorResponse(BaseModel):
    detail: str
    field: str | None = None


def create_app(generator: Any, generator_name: str, model: dict | None = None,
               config: ServiceConfig | None = None) -> FastAPI:
    """The service around one loaded ``generator`` (anything with ``predict``, see :mod:`grasping.api`)."""
    config = config or ServiceConfig()
    app = FastAPI(title="grasping", version="1", description=__doc__.split("\n\n")[0])
    executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="predict")
    state = {"waiting": 0, "served": 0}
    lock = threading.Lock()
    errors = {400: {"model": ErrorResponse}, 413: {"model": ErrorResponse}, 422: {"model": ErrorResponse},
              503: {"model": ErrorResponse}, 504: {"model": ErrorResponse}}

    @app.exception_handler(InputError)
    async def _input_error(request: Request, exc: InputError):
        return _error(_status(exc), exc.field, str(exc))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        first = exc.errors()[0]
        field = ".".join(str(p) for p in first["loc"])
        return _error(422, field, f"{field}: {first['msg']}")

    @app.get("/v1/health")
    async def health() -> dict:
        return {"status": "ok", "generator": generator_name, "waiting": state["waiting"], "served": state["served"]}

    @app.get("/v1/model")
    async def model_info() -> dict:
        return {"generator": generator_name, "model": model, "gripper": GRIPPER, "schema": SCHEMA,
                "limits": {"max_request_bytes": config.max_request_bytes, "time_budget_s": config.time_budget_s,
                           "max_queue": config.max_queue}}

    @app.post("/v1/grasps", responses={200: {"model": GraspsResponse}, **errors},
              openapi_extra={"requestBody": {"required": True, "content": {
                  "multipart/form-data": {"schema": {"$ref": "#/components/schemas/MultipartGraspRequest"}},
                  "application/json": {"schema": {"$ref": "#/components/schemas/GraspRequest"}}}}})
    async def grasps(request: Request):
        arrival = time.monotonic()
        depth, K, mask, rgb, options = await _parse(request, config)
        with lock:
            if state["waiting"] >= config.max_queue:
                return _error(503, None, f"busy: {state['waiting']} requests are waiting (max_queue "
                              f"{config.max_queue}); retry later")
            state["waiting"] += 1
        future = executor.submit(predict_bytes, generator, depth, K, mask, rgb, options)
        try:
            remaining = config.time_budget_s - (time.monotonic() - arrival)
            prediction = await asyncio.wait_for(asyncio.wrap_future(future), timeout=max(remaining, 0.0))
        except TimeoutError:
            future.cancel()
            return _error(504, None, f"no answer within the time budget of {config.time_budget_s} s "
                          f"(requests waiting: {state['waiting']})")
        except InputError as e:
            return _error(_status(e), e.field, str(e))
        finally:
            with lock:
                state["waiting"] -= 1
        state["served"] += 1
        return JSONResponse(document(prediction, generator_name, model))

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for cls in (GraspRequest, IntrinsicsModel, PredictOptions, GraspsResponse):
                js = cls.model_json_schema(ref_template="#/components/schemas/{model}", by_alias=True)
                components.update(js.pop("$defs", {}))
                components[cls.__name__] = js
            components["MultipartGraspRequest"] = {
                "type": "object", "required": ["depth", "intrinsics"], "properties": {
                    "depth": {"type": "string", "format": "binary", "description": GraspRequest.model_fields["depth"].description},
                    "mask": {"type": "string", "format": "binary", "description": GraspRequest.model_fields["mask"].description},
                    "rgb": {"type": "string", "format": "binary", "description": GraspRequest.model_fields["rgb"].description},
                    "intrinsics": {"type": "string", "description": "JSON object, see IntrinsicsModel."},
                    "options": {"type": "string", "description": "JSON object, see PredictOptions."}}}
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi
    return BodyLimit(app, config.max_request_bytes)


class BodyTooLarge(InputError):
    """A request body over the service's max_request_bytes (413)."""

    def __init__(self, max_bytes: int, declared: str | None = None):
        super().__init__("body", f"{declared} bytes declared; at most {max_bytes}" if declared
                         else f"more than {max_bytes} bytes; at most {max_bytes}")


def _status(error: InputError) -> int:
    """413 for a body too large, 415 for a wrong content type, 400 for an unreadable body, else 422."""
    if isinstance(error, BodyTooLarge):
        return 413
    return {"content-type": 415, "body": 400}.get(error.field, 422)


class BodyLimit:
    """ASGI middleware: a body over ``max_bytes`` (declared or streamed) gets 413 before it is parsed."""

    def __init__(self, app: FastAPI, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    def __getattr__(self, name):  # the wrapped app's attributes (routes, openapi, ...) stay reachable
        return getattr(self.app, name)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers", [])).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_bytes):
            error = BodyTooLarge(self.max_bytes, declared.decode(errors="replace"))
            return await _send_json(send, 413, {"detail": str(error), "field": "body"})
        received, started = 0, False

        async def limited_receive():
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        async def tracking_send(message):
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as error:  # raised where no handler of the app saw it
            if not started:
                await _send_json(send, 413, {"detail": str(error), "field": "body"})


async def _send_json(send, status: int, body: dict) -> None:
    data = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(data)).encode())]})
    await send({"type": "http.response.body", "body": data})


def _error(status: int, field: str | None, detail: str) -> JSONResponse:
    return JSONResponse({"detail": detail, "field": field}, status_code=status)


async def _parse(request: Request, config: ServiceConfig):
    """(depth bytes, Intrinsics, mask bytes | None, rgb bytes | None, PredictOptions) of a request."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if kind == "multipart/form-data":
        try:
            form = await request.form(max_files=len(FILE_PARTS), max_fields=len(TEXT_PARTS),
                                      max_part_size=config.max_request_bytes)
        except BodyTooLarge:
            raise
        except Exception as e:  # noqa: BLE001 (starlette and python-multipart raise several types for a broken body)
            raise InputError("body", f"not a readable multipart form ({type(e).__name__}: {e})") from None
        unknown = sorted(set(form.keys()) - set(FILE_PARTS) - set(TEXT_PARTS))
        if unknown:
            raise InputError(unknown[0], f"unknown form part; expected {', '.join(FILE_PARTS + TEXT_PARTS)}")
        if len(form.getlist("depth")) > 1:
            raise InputError("depth", "given more than once")
        files = {}
        for name in FILE_PARTS:
            part = form.get(name)
            if part is None:
                files[name] = None
            elif isinstance(part, UploadFile):
                files[name] = await part.read()
            else:
                raise InputError(name, "expected a file part (the bytes of a PNG or .npy file), got a text field")
        texts = {}
        for name in TEXT_PARTS:
            part = form.get(name)
            if isinstance(part, UploadFile):
                part = (await part.read()).decode("utf-8", errors="replace")
            texts[name] = part
        if files["depth"] is None:
            raise InputError("depth", "missing; expected a file part with a 16-bit PNG or .npy depth image")
        if texts["intrinsics"] is None:
            raise InputError("intrinsics", "missing; expected a JSON object with fx, fy, cx, cy (pixels)")
        intrinsics = _json_object(texts["intrinsics"], "intrinsics")
        options = _json_object(texts["options"], "options") if texts["options"] is not None else {}
        depth, mask, rgb = files["depth"], files["mask"], files["rgb"]
    elif kind == "application/json":
        try:
            body = json.loads(await request.body())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError("body", f"not valid JSON ({e})") from None
        if not isinstance(body, dict):
            raise InputError("body", f"expected a JSON object, got {type(body).__name__}")
        unknown = sorted(set(body) - set(FILE_PARTS) - set(TEXT_PARTS))
        if unknown:
            raise InputError(unknown[0], f"unknown key; expected {', '.join(FILE_PARTS + TEXT_PARTS)}")
        for name in ("depth", "intrinsics"):
            if body.get(name) is None:
                raise InputError(name, "missing")
        depth = _base64(body["depth"], "depth")
        mask = None if body.get("mask") is None else _base64(body["mask"], "mask")
        rgb = None if body.get("rgb") is None else _base64(body["rgb"], "rgb")
        intrinsics = body["intrinsics"]
        options = body.get("options") or {}
    else:
        raise InputError("content-type", f"expected multipart/form-data or application/json, got {kind or 'none'!r}")
    K = Intrinsics.from_dict(intrinsics)
    if not isinstance(options, dict):
        raise InputError("options", f"expected a JSON object, got {type(options).__name__}")
    return depth, K, mask, rgb, checked_options(json.dumps(options))


def _json_object(text: str, field: str) -> dict:
    try:
        value = json.loads(text)
    except (json.JSONDecodeError, TypeError) as e:
        raise InputError(field, f"not valid JSON ({e})") from None
    if not isinstance(value, dict):
        raise InputError(field, f"expected a JSON object, got {type(value).__name__}")
    return value


def _base64(value, field: str) -> bytes:
    if not isinstance(value, str):
        raise InputError(field, f"expected a base64 string, got {type(value).__name__}")
    try:
        return base64.b64decode(value, validate=True)
    except (binascii.Error, ValueError):
        raise InputError(field, "not valid base64") from None


def serve(generator: Any, generator_name: str, model: dict | None = None, host: str = "127.0.0.1",
          port: int = 8000, config: ServiceConfig | None = None, log_level: str = "info") -> None:
    """Run the service until interrupted (uvicorn, one process)."""
    import uvicorn

    uvicorn.run(create_app(generator, generator_name, model, config), host=host, port=port, log_level=log_level,
                workers=1, access_log=False)
