"""The FastAPI application of `emrec serve`: the REST API and the page of the four views.

Every route is a thin shell over `Service` (and through it over `emrec.Recognizer`); errors come
back as JSON ``{"detail": "<what went wrong, in words>", ...}`` with a 4xx status:

=====  ===================================================================================
400    a malformed path ('..', NUL), an empty or missing upload field
403    a path outside the data roots (also through a symbolic link), or no data roots set
404    a path, job, recognition or step image that does not exist
409    no model yet (train one first), or a job is already running
413    an upload over the size limit
415    an upload that is not an image (or a truncated one, or one with too many pixels)
422    a pipeline step failed (no face found ...), a dataset that can't be used, bad parameters
=====  ===================================================================================
"""

from __future__ import annotations

import os
import time
from importlib import resources
from pathlib import Path
from typing import Iterable, Literal, Sequence

import cv2
from fastapi import FastAPI, File, HTTPException, Query, Request, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field
from starlette.middleware.trustedhost import TrustedHostMiddleware

from .. import __version__, facs
from ..acquisition import DetectorOptions
from ..errors import STEP_READ, DatasetError, ModelError, StepError
from ..evaluation import FAILED
from ..recognizer import sample_image_path
from ..steps import STEP_NAMES
from .roots import PathRefused
from .rosfeed import KEPT as ROS_KEPT
from .rosfeed import RosFeed
from .service import STEP_TITLES, Busy, NotFound, RecognitionFailed, Service
from .uploads import DEFAULT_MAX_BYTES, DEFAULT_MAX_PIXELS

#: Upload paths whose request bodies are limited before they are read.
UPLOAD_PATHS = ("/api/recognitions",)
#: Room for the multipart envelope (boundaries, part headers) beyond the file itself.
MULTIPART_SLACK = 64 * 1024
#: Host names a server bound to the loopback interface answers (a guard against DNS rebinding).
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")

# The page's own files: no inline scripts, nothing from elsewhere. /docs (Swagger UI) loads its
# assets from a CDN, so it gets no policy.
CSP = ("default-src 'self'; img-src 'self' blob: data:; style-src 'self'; script-src 'self'; "
       "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'")


def static_dir() -> Path:
    return Path(str(resources.files("emrec.web") / "static"))


# --------------------------------------------------------------------------- request bodies


class PathRequest(BaseModel):
    path: str = Field(..., description="absolute, or relative to a data root", examples=["images/face_happy.jpg"])


class TrainingRequest(BaseModel):
    path: str = Field(..., description="labelled folder or manifest.csv inside a data root", examples=["training"])
    fixed: bool = Field(False, description="no grid search: the C and gamma of the thesis's Table 6.5")
    grouped: bool = Field(False, description="person-grouped cross-validation folds")
    folds: int = Field(10, ge=2, le=50, description="cross-validation folds of the grid search")
    extra_combinations: bool = Field(True, description="train the emotion SVM on every ROI1 x ROI2 combination")
    # Unset: as the model served now (GET /api/model), so that retraining keeps the system in use.
    points: Literal["contour", "landmarks"] | None = Field(
        None, description="feature points: contour (the thesis's) or landmarks (dlib); unset: the served model's")
    align: bool | None = Field(None, description="level the eyes before normalisation; unset: the served model's")
    emotion_stage: Literal["thesis", "fusion", "single"] | None = Field(
        None, description="whose answer the model gives; unset: the served model's (thesis without a model)")


# --------------------------------------------------------------------------- middleware


class _UploadLimit:
    """Refuse upload bodies over the limit before they are parsed (413), by Content-Length and by
    counting what arrives (chunked uploads have no length)."""

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes + MULTIPART_SLACK

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["path"] not in UPLOAD_PATHS:
            return await self.app(scope, receive, send)
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            return await _too_large(self.max_bytes - MULTIPART_SLACK)(scope, receive, send)
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.max_bytes:  # FastAPI re-raises HTTPExceptions from body parsing
                raise HTTPException(413, _too_large_text(self.max_bytes - MULTIPART_SLACK))
            return message

        return await self.app(scope, counted, send)


def _too_large_text(limit: int) -> str:
    size = f"{limit / 1024 / 1024:g} MiB" if limit >= 1024 * 1024 else f"{limit} bytes"
    return f"the upload is larger than this server's limit of {size}"


def _too_large(limit: int) -> JSONResponse:
    return JSONResponse({"detail": _too_large_text(limit)}, status_code=413)


def _error(status: int, detail: str, **extra) -> JSONResponse:
    return JSONResponse({"detail": detail, **extra}, status_code=status)


# --------------------------------------------------------------------------- the app


#: The recognitions' `min_face` query parameter: this request's smallest face.
MIN_FACE_QUERY = Query(None, gt=0, le=1, description="smallest face searched, as a share of the image's shorter "
                                                    "side (default: the server's, /api/config min_face)")
#: The recognitions' `both_detectors` query parameter (DetectorOptions.both_detectors).
BOTH_DETECTORS_QUERY = Query(None, description="also run the fallback face detector (BlazeFace) and add the faces "
                                               "the Haar cascade missed, e.g. a masked person in a group "
                                               "(default: the server's, /api/config both_detectors)")


def create_app(
    model="default",
    *,
    data_roots: Sequence[str | os.PathLike] = (),
    model_out: str | os.PathLike | None = None,
    max_upload_bytes: int = DEFAULT_MAX_BYTES,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    allowed_hosts: Iterable[str] | None = None,
    min_face: float | None = None,
    ros_feed: RosFeed | None = None,
    model_file: str | os.PathLike | None = None,
    detector: DetectorOptions | None = None,
) -> FastAPI:
    """The web GUI and REST API on a new `Service` (see its parameters).

    allowed_hosts: Host header values answered (None: any); `emrec serve` passes the loopback
    names when bound to 127.0.0.1, so a web page elsewhere can't reach the API by DNS rebinding.
    min_face: the detector's smallest face, a share of the shorter side (None: the default).
    ros_feed: what the emrec ROS node received, where the node serves this GUI beside it
        (emrec.web.rosfeed; GET /api/ros): the Overview shows each input as it arrives.
    model_file: the file an EmrecModel `model` was loaded from (Service).
    detector: the face detection, where more than min_face is set (the ROS node's, beside it).
    """
    if detector is None:
        detector = DetectorOptions() if min_face is None else DetectorOptions(min_face_fraction=min_face)
    elif min_face is not None:
        raise ValueError("give min_face or detector, not both")
    service = Service(model, data_roots=data_roots, model_out=model_out, model_file=model_file,
                      max_upload_bytes=max_upload_bytes, max_pixels=max_pixels, detector=detector)
    app = FastAPI(
        title="emrec",
        version=__version__,
        summary="Facial expression recognition (emotions and FACS Action Units) after the 2013 thesis",
        description="The four views of the thesis's GUI (section 5.3) at `/`, on this API. "
                    "Server paths must lie inside the data roots the server was started with.",
    )
    app.state.service = service
    app.add_middleware(_UploadLimit, max_bytes=max_upload_bytes)
    if allowed_hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(allowed_hosts))

    @app.middleware("http")
    async def headers(request: Request, call_next):
        response = await call_next(request)
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        path = request.url.path
        if path.startswith("/api/"):
            response.headers.setdefault("Cache-Control", "no-store")
        if not path.startswith(("/docs", "/redoc")):
            response.headers.setdefault("Content-Security-Policy", CSP)
        return response

    # --- errors: always {"detail": "in words", ...} ------------------------------------------

    @app.exception_handler(PathRefused)
    async def _refused(request, exc: PathRefused):
        return _error(exc.status, exc.message)

    @app.exception_handler(Busy)
    async def _busy(request, exc: Busy):
        return _error(409, str(exc), job=exc.job.to_dict())

    @app.exception_handler(ModelError)
    async def _no_model(request, exc: ModelError):
        return _error(409, str(exc))

    @app.exception_handler(DatasetError)
    async def _dataset(request, exc: DatasetError):
        return _error(422, str(exc))

    @app.exception_handler(NotFound)
    async def _not_found(request, exc: NotFound):
        return _error(404, str(exc))

    @app.exception_handler(StepError)
    async def _unreadable(request, exc: StepError):
        status = 415 if exc.step == STEP_READ else 422
        return _error(status, str(exc), error=exc.to_dict())

    @app.exception_handler(RecognitionFailed)
    async def _failed(request, exc: RecognitionFailed):
        status = 415 if exc.error.step == STEP_READ else 422
        return _error(status, str(exc), **exc.reply)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request, exc: RequestValidationError):
        words = "; ".join(f"{'.'.join(str(p) for p in e.get('loc', ())[1:]) or 'request'}: {e.get('msg')}"
                          for e in exc.errors())
        return _error(422, words or "invalid request", errors=jsonable(exc.errors()))

    # --- the page --------------------------------------------------------------------------

    static = static_dir()
    app.mount("/static", StaticFiles(directory=static), name="static")

    @app.api_route("/", methods=["GET", "HEAD"], include_in_schema=False)
    def index():
        return FileResponse(static / "index.html", media_type="text/html")

    # --- service information ---------------------------------------------------------------

    @app.get("/api/health", tags=["service"], summary="Liveness, version and whether a model is loaded")
    def health():
        return {"status": "ok", "version": __version__, "model": service.recognizer.model is not None,
                "job": next((j.id for j in service.jobs.values() if j.active), None)}

    @app.get("/api/config", tags=["service"], summary="What the page needs: data roots, defaults, limits, names")
    def config():
        return {
            "version": __version__,
            "data_roots": list(service.roots),
            "defaults": service.roots.defaults(),
            "max_upload_bytes": service.max_upload_bytes,
            "max_pixels": service.max_pixels,
            "min_face": service.detector.min_face_fraction,
            "both_detectors": service.detector.both_detectors,
            "emotions": list(facs.EMOTIONS),
            "failed_label": FAILED,
            "au_names": {str(k): v for k, v in facs.AU_NAMES.items()},
            "steps": [{"name": n, "title": STEP_TITLES[n]} for n in STEP_NAMES],
            "model": service.model_info(),
            "training_defaults": service.training_defaults(),
            "ros": ros_feed is not None,
        }

    @app.get("/api/model", tags=["service"], summary="The model in use and the file training writes")
    def model_info():
        return service.model_info()

    # --- recognition -----------------------------------------------------------------------

    @app.post("/api/recognitions", tags=["recognition"], summary="Recognise an uploaded image",
              description="Multipart field `image`. Returns the core's Result (emotion by distances and "
                          "by angles, AU codes, points in input-image pixels, wrinkles, scores, timings) "
                          "plus `recognition_id`, `image_size` and, with `steps=true`, `step_images` "
                          "(URLs of the detailed view's images).")
    async def recognize_upload(image: UploadFile = File(..., description="the image file"),
                               steps: bool = Query(False, description="keep the step images"),
                               min_face: float | None = MIN_FACE_QUERY,
                               both_detectors: bool | None = BOTH_DETECTORS_QUERY):
        t0 = time.perf_counter()
        data = await image.read(service.max_upload_bytes + 1)
        if len(data) > service.max_upload_bytes:
            return _too_large(service.max_upload_bytes)
        name = os.path.basename(image.filename or "") or "upload"
        if not data:
            return _error(400, f"{name}: the uploaded file is empty")
        array = await run_in_threadpool(service.decode_upload, data, name)
        read_ms = (time.perf_counter() - t0) * 1000.0
        return await run_in_threadpool(lambda: service.recognize(array, name, steps=steps, read_ms=read_ms,
                                                                 min_face=min_face, both_detectors=both_detectors))

    @app.post("/api/recognitions/by-path", tags=["recognition"],
              summary="Recognise an image on the server, by a path inside the data roots")
    def recognize_path(body: PathRequest, steps: bool = Query(False, description="keep the step images"),
                       min_face: float | None = MIN_FACE_QUERY,
                       both_detectors: bool | None = BOTH_DETECTORS_QUERY):
        t0 = time.perf_counter()
        array, source = service.read_path(body.path)
        return service.recognize(array, source, steps=steps, read_ms=(time.perf_counter() - t0) * 1000.0,
                                 min_face=min_face, both_detectors=both_detectors)

    @app.get("/api/recognitions/{recognition_id}/steps/{name}.png", tags=["recognition"],
             summary="A step image of a recent recognition (PNG)",
             response_class=Response, responses={200: {"content": {"image/png": {}}}})
    def step_image(recognition_id: str, name: str):
        return Response(service.steps.png(recognition_id, name), media_type="image/png")

    @app.get("/api/images", tags=["recognition"], summary="An image inside the data roots, as PNG (to show it)",
             response_class=Response, responses={200: {"content": {"image/png": {}}}})
    def server_image(path: str = Query(..., description="absolute, or relative to a data root")):
        array, _ = service.read_path(path)
        ok, buf = cv2.imencode(".png", array, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        return Response(buf.tobytes(), media_type="image/png")

    @app.get("/api/sample", tags=["recognition"], summary="The sample image shipped with emrec (JPEG)",
             response_class=FileResponse, responses={200: {"content": {"image/jpeg": {}}}})
    def sample():
        return FileResponse(sample_image_path(), media_type="image/jpeg", filename=sample_image_path().name)

    # --- the ROS node's inputs (appendix E.2), where the node serves this GUI ----------------

    @app.get("/api/ros", tags=["ros"], summary="The inputs the emrec ROS node received, and what it published",
             description="Where the node serves the GUI (its `gui` parameter): the last few inputs "
                         "(paths on emrec_path, camera images), each with the node's emrec/result "
                         "message, numbered; `after` returns only newer ones. `enabled` is false "
                         "where this server is not a node's.")
    def ros_events(after: int = Query(0, ge=0, description="only events numbered after this one")):
        if ros_feed is None:
            return {"enabled": False, "events": []}
        return {"enabled": True, "events": [e.to_dict() for e in ros_feed.since(after)]}

    @app.get("/api/ros/{event_id}/image.png", tags=["ros"], summary="The input image of a ROS event (PNG)",
             response_class=Response, responses={200: {"content": {"image/png": {}}}})
    def ros_image(event_id: int):
        png = ros_feed.image_png(event_id) if ros_feed is not None else None
        if png is None:
            return _error(404, f"no image of ROS event {event_id} is kept (only the last {ROS_KEPT} are)")
        return Response(png, media_type="image/png")

    # --- datasets and jobs -----------------------------------------------------------------

    @app.post("/api/datasets/inspect", tags=["datasets"],
              summary="Load a labelled folder or manifest: images per emotion and what could not be labelled")
    def inspect_dataset(body: PathRequest):
        return service.summary(service.dataset(body.path))

    @app.post("/api/jobs/training", status_code=202, tags=["jobs"],
              summary="Start training on a labelled folder (a background job)",
              description="On success the new model is written atomically (the old file kept as "
                          "*.previous.json) and used from then on; a failed training changes nothing.")
    def start_training(body: TrainingRequest):
        job = service.start_training(body.path, fixed=body.fixed, grouped=body.grouped, folds=body.folds,
                                     extra_combinations=body.extra_combinations, points=body.points,
                                     align=body.align, emotion_stage=body.emotion_stage)
        return job.to_dict()

    @app.post("/api/jobs/evaluation", status_code=202, tags=["jobs"],
              summary="Start evaluating the model in use on a labelled folder (a background job)")
    def start_evaluation(body: PathRequest):
        return service.start_evaluation(body.path).to_dict()

    @app.get("/api/jobs", tags=["jobs"], summary="Recent jobs, newest last")
    def jobs():
        return [j.to_dict() for j in list(service.jobs.values())]

    @app.get("/api/jobs/{job_id}", tags=["jobs"],
             summary="A job's state, progress (done / total, current file) and, once done, its result")
    def job(job_id: str):
        return service.job(job_id).to_dict()

    return app


def jsonable(value):
    """Validation error details with anything non-JSON (exceptions in ctx) as text."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)
