"""What the ROS 2 and the ROS 1 node share; no ROS import, so all of it is tested without ROS.

The node of appendix E.2: an image path comes in on ``emrec_path``, the emotion by distance
parameters goes out on ``emrec``. Beyond the thesis, in the conventions of ROS perception nodes:
camera images (sensor_msgs/Image) on a configurable topic, the full result as JSON on
``emrec/result`` (with the input image's header), an annotated image on ``emrec/image``.

The ROS shells (`ros2_node`, `ros1_node`) only turn messages into the plain values used here
(`ImageFrame`, header dicts) and hand `RecognitionWorker` the functions that publish. The worker
recognises on its own thread, so the middleware's callbacks never block:

- paths are requests, answered in order (up to PATH_QUEUE_DEPTH waiting; beyond, the oldest is
  dropped with a warning);
- camera images are a stream: only the newest waits (IMAGE_QUEUE_DEPTH = 1); images that arrive
  while one is recognised replace it and are counted as dropped, never queued without bound;
- a bad input (missing file, not an image, no face, outside the data roots, an encoding we can't
  read) logs a warning, publishes an error on ``emrec/result`` and nothing on ``emrec``; the
  node carries on.
"""

from __future__ import annotations

import json
import os
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Mapping, Protocol, Sequence

import cv2
import numpy as np

from ..acquisition import DetectorOptions, parse_min_face
from ..errors import STEP_READ, EmrecError, StepError
from ..imageio import to_bgr8
from ..roots import RootFolders
from ..steps import annotate

# --- names (appendix E.2; relative, so they follow the node's namespace and remappings) ---------

NODE_NAME = "emrec"
#: The thesis's topics: a path in, the emotion (by distance parameters) out.
PATH_TOPIC = "emrec_path"
EMOTION_TOPIC = "emrec"
#: Beyond the thesis: the full result as JSON, and the annotated image.
RESULT_TOPIC = "emrec/result"
ANNOTATED_TOPIC = "emrec/image"

#: Paths waiting to be recognised; more than this and the oldest is dropped (with a warning).
PATH_QUEUE_DEPTH = 10
#: Camera images waiting: only the newest (a stream, not a list of requests).
IMAGE_QUEUE_DEPTH = 1
#: The node refuses image files and messages beyond these (a wrong path must not fill the memory).
MAX_FILE_BYTES = 64 * 1024 * 1024
MAX_PIXELS = 50_000_000
#: Repeated errors on camera images (a stream without a face) are logged once per this many seconds.
IMAGE_WARNING_PERIOD_S = 5.0

#: The step named in errors the node itself finds (not a pipeline step of Figure 5.1).
STEP_INTERNAL = "internal error"


# --- parameters: one table for ROS 2 declarations, ROS 1 private parameters, docs and files -----

@dataclass(frozen=True)
class Param:
    name: str
    default: object
    kind: str  # "string", "string_array", "bool" or "double"
    description: str


PARAMETERS: tuple[Param, ...] = (
    Param("model", "default", "string",
          'model file written by `emrec train`, or "default" for the model shipped with emrec'),
    Param("points", "", "string",
          'feature-point backend: "contour" (the thesis\'s contour points, Algorithm 4), or another one '
          'this emrec offers; "": the one the model was trained with'),
    Param("data_roots", [], "string_array",
          "the only folders paths on emrec_path may name (symbolic links resolved; relative paths are "
          "taken inside them); empty: any file the node can read"),
    Param("image_topic", "", "string",
          'sensor_msgs/Image topic to recognise (bgr8, rgb8, mono8, bgra8, rgba8, mono16); "": off'),
    Param("publish_image", False, "bool",
          "publish the input with face box, feature points and emotion on emrec/image"),
    Param("rate_log_interval", 10.0, "double",
          "seconds between log lines of the processing rate (0: no rate log)"),
    Param("min_face", DetectorOptions.min_face_fraction, "double",
          "smallest face searched, as a share of the image's shorter side, in (0, 1]; 0.1 finds faces "
          "half as large (further from the camera) at ~1.8 times the time per image"),
    Param("both_detectors", False, "bool",
          "run the fallback face detector (BlazeFace) on every image too and add the faces the Haar "
          "cascade missed (a masked or turned person beside others; the result's faces); ~1.3 times "
          "the time of a 1024x681 image"),
    Param("gui", "", "string",
          'serve the web GUI (the thesis\'s four views, appendix E.2) beside the node at PORT or HOST:PORT '
          '(host 127.0.0.1 unless given), showing each input as it arrives; needs emrec[web]; "": off'),
)
PARAMETER_NAMES = tuple(p.name for p in PARAMETERS)
#: Parameters given as text or as a number: `gui:=8000` is an integer to ROS 2's command line and
#: to rosparam, `gui:=127.0.0.1:8000` text. ROS 2 declares them with dynamic typing.
EITHER_TEXT_OR_NUMBER = ("gui",)


class ParameterError(EmrecError):
    """A node parameter has a value the node can't start with."""


class DataRoots(RootFolders):
    """The folders paths may name (the ``data_roots`` parameter), resolved once at start-up.

    With no roots, any path is accepted (the thesis's node). With roots, a relative path is taken
    inside each root in turn (the first where it exists), and the real path (symbolic links and
    ``..`` resolved) must lie in a root; whether a refused file exists is not told.
    """

    @staticmethod
    def not_a_folder(path: str) -> Exception:
        return ParameterError(f"data_roots: {path} is not a folder")

    def resolve(self, text: str) -> str:
        """The real path a message's `text` names, or StepError ("read image") if it is refused."""
        raw = text.strip()
        if not raw:
            raise StepError(STEP_READ, "empty path")
        if "\x00" in raw:
            raise StepError(STEP_READ, "the path holds a NUL character", raw)
        if not self.real:
            return os.path.realpath(raw)
        if os.path.isabs(raw):
            candidates = [raw]
        else:
            candidates = [os.path.join(root, raw) for root in self.given]
        inside = [c for c in candidates if self.contains(c)]
        if not inside:
            raise StepError(STEP_READ, f"outside the node's data_roots ({', '.join(self.given)}); refused", raw)
        return os.path.realpath(next((c for c in inside if os.path.exists(c)), inside[0]))


@dataclass(frozen=True)
class NodeConfig:
    model: str = "default"
    points: str = ""
    data_roots: tuple[str, ...] = ()
    image_topic: str = ""
    publish_image: bool = False
    rate_log_interval: float = 10.0
    min_face: float = DetectorOptions.min_face_fraction
    both_detectors: bool = False
    gui: tuple[str, int] | None = None  # (host, port) of the web GUI served beside the node
    roots: DataRoots = field(default_factory=DataRoots, compare=False, repr=False)

    @classmethod
    def from_values(cls, values: Mapping[str, object]) -> "NodeConfig":
        """Check and convert the parameters as the middleware gave them (None: not set)."""
        unknown = set(values) - set(PARAMETER_NAMES)
        if unknown:
            raise ParameterError(f"unknown parameter(s) {', '.join(sorted(unknown))}; known: {', '.join(PARAMETER_NAMES)}")
        v = {p.name: p.default for p in PARAMETERS}
        v.update({k: x for k, x in values.items() if x is not None})
        roots = _string_list("data_roots", v["data_roots"])
        return cls(
            model=_string("model", v["model"], empty_ok=False),
            points=_string("points", v["points"]),
            data_roots=tuple(roots),
            image_topic=_string("image_topic", v["image_topic"]),
            publish_image=_bool("publish_image", v["publish_image"]),
            rate_log_interval=_seconds("rate_log_interval", v["rate_log_interval"]),
            min_face=_share("min_face", v["min_face"]),
            both_detectors=_bool("both_detectors", v["both_detectors"]),
            gui=_address("gui", v["gui"]),
            roots=DataRoots(roots),
        )


def _string(name: str, value: object, empty_ok: bool = True) -> str:
    if not isinstance(value, str):
        raise ParameterError(f"{name}: expected a string, got {value!r}")
    if not empty_ok and not value.strip():
        raise ParameterError(f"{name}: must not be empty")
    return value.strip()


def _string_list(name: str, value: object) -> list[str]:
    if isinstance(value, str):  # ROS 1: _data_roots:=/srv/faces is one folder
        return [value] if value.strip() else []
    if isinstance(value, (list, tuple)) and all(isinstance(x, str) for x in value):
        return [x for x in value if x.strip()]
    raise ParameterError(f"{name}: expected a list of folders, got {value!r}")


def _bool(name: str, value: object) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "false", "1", "0", "yes", "no"):
        return value.strip().lower() in ("true", "1", "yes")
    raise ParameterError(f"{name}: expected true or false, got {value!r}")


def _seconds(name: str, value: object) -> float:
    try:
        seconds = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a number of seconds, got {value!r}") from None
    if not seconds >= 0:
        raise ParameterError(f"{name}: must be >= 0, got {value!r}")
    return seconds


def _share(name: str, value: object) -> float:
    try:
        return parse_min_face(value)
    except ValueError as exc:
        raise ParameterError(f"{name}: {exc}") from None


def _address(name: str, value: object) -> tuple[str, int] | None:
    """ "" -> None; "8000" -> ("127.0.0.1", 8000); "HOST:PORT" (IPv6: "[::1]:8000") -> (HOST, PORT)."""
    if isinstance(value, int) and not isinstance(value, bool):  # ROS 1 reads _gui:=8000 as a number
        value = str(value)
    text = _string(name, value)
    if not text:
        return None
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else "127.0.0.1"
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 < number <= 65535 or (sep and not host):
        raise ParameterError(f"{name}: expected PORT or HOST:PORT (a port from 1 to 65535), got {value!r}")
    return host, number


def make_recognizer(config: NodeConfig):
    """The Recognizer of the node's `model`, `points`, `min_face` and `both_detectors` parameters."""
    from ..recognizer import Recognizer

    try:
        return Recognizer(config.model, points=config.points or None,
                          detector=DetectorOptions(min_face_fraction=config.min_face,
                                                   both_detectors=config.both_detectors))
    except ValueError as exc:
        raise ParameterError(f"points: {exc}") from None


def describe(config: NodeConfig, recognizer=None) -> str:
    """The start-up log line: what the node reads and publishes."""
    trained = ""
    model = getattr(recognizer, "model", None)
    if model is not None:
        n = model.metadata.get("trained_on", {}).get("n_images")
        trained = f" (trained on {n} images)" if n else ""
    roots = ", ".join(config.roots.given) if config.roots else "any path (data_roots not set)"
    inputs = PATH_TOPIC + (f", camera {config.image_topic}" if config.image_topic else "")
    outputs = ", ".join([EMOTION_TOPIC, RESULT_TOPIC] + ([ANNOTATED_TOPIC] if config.publish_image else []))
    points = getattr(recognizer, "points", None) or config.points or "contour"
    faces = f"faces from {config.min_face:g} of the shorter side" + (", both detectors" if config.both_detectors else "")
    return (f"emrec node ready: model {config.model}{trained}, points {points}, {faces}; "
            f"reads {roots}; subscribed to {inputs}; publishing {outputs}")


# --- sensor_msgs/Image <-> numpy (no cv_bridge: Debian's needs numpy < 2) ------------------------

@dataclass(frozen=True)
class ImageFrame:
    """A sensor_msgs/Image as plain values (the same fields on ROS 1 and ROS 2)."""

    encoding: str
    height: int
    width: int
    step: int
    data: bytes | bytearray | memoryview | Sequence[int]
    is_bigendian: bool = False
    header: dict | None = None


#: encoding -> (channels, bytes per channel, conversion to OpenCV's BGR order or None).
ENCODINGS: dict[str, tuple[int, int, int | None]] = {
    "bgr8": (3, 1, None), "8UC3": (3, 1, None),
    "rgb8": (3, 1, cv2.COLOR_RGB2BGR),
    "mono8": (1, 1, None), "8UC1": (1, 1, None),
    "bgra8": (4, 1, None), "8UC4": (4, 1, None),
    "rgba8": (4, 1, cv2.COLOR_RGBA2BGR),
    "mono16": (1, 2, None), "16UC1": (1, 2, None),
    "bgr16": (3, 2, None), "rgb16": (3, 2, cv2.COLOR_RGB2BGR),
}


def image_to_bgr(frame: ImageFrame, source: str | None = None) -> np.ndarray:
    """The 8-bit BGR array of an image message; StepError ("read image") for one we can't read."""
    if frame.encoding not in ENCODINGS:
        raise StepError(STEP_READ, f"unsupported image encoding {frame.encoding!r}; "
                                   f"supported: {', '.join(ENCODINGS)}", source)
    channels, depth, conversion = ENCODINGS[frame.encoding]
    h, w, step = int(frame.height), int(frame.width), int(frame.step)
    if h <= 0 or w <= 0:
        raise StepError(STEP_READ, f"empty image ({w}x{h})", source)
    if h * w > MAX_PIXELS:
        raise StepError(STEP_READ, f"{w}x{h} is more than the {MAX_PIXELS} pixels the node reads", source)
    row = w * channels * depth
    if step < row:
        raise StepError(STEP_READ, f"step {step} is less than width x bytes per pixel ({row})", source)
    buf = _bytes_view(frame.data)
    if buf.size < step * h:
        raise StepError(STEP_READ, f"image data has {buf.size} bytes; height x step needs {step * h}", source)
    rows = buf[: step * h].reshape(h, step)[:, :row]
    if depth == 2:
        pixels = rows.copy().view(">u2" if frame.is_bigendian else "<u2").astype(np.uint16)
    else:
        pixels = rows
    img = pixels.reshape(h, w, channels) if channels > 1 else pixels.reshape(h, w)
    if conversion is not None:
        img = cv2.cvtColor(np.ascontiguousarray(img), conversion)
    return to_bgr8(np.ascontiguousarray(img), source)


def _bytes_view(data) -> np.ndarray:
    """The bytes of a message's data field (bytes on ROS 1, array.array('B') on ROS 2) as uint8, uncopied."""
    if isinstance(data, np.ndarray):
        return data.view(np.uint8).ravel()
    try:
        return np.frombuffer(data, np.uint8)
    except TypeError:  # a list of ints
        return np.asarray(data, np.uint8)


def bgr_to_image_fields(image: np.ndarray) -> dict:
    """The fields of a bgr8 sensor_msgs/Image holding `image` (header left to the caller)."""
    img = to_bgr8(image)
    h, w = img.shape[:2]
    return {"height": h, "width": w, "encoding": "bgr8", "is_bigendian": 0, "step": w * 3, "data": img.tobytes()}


def header_dict(sec: int, nanosec: int, frame_id: str) -> dict:
    """A std_msgs/Header as it appears in the JSON result (ROS 1's secs/nsecs named as ROS 2's)."""
    return {"stamp": {"sec": int(sec), "nanosec": int(nanosec)}, "frame_id": str(frame_id)}


# --- the JSON of emrec/result --------------------------------------------------------------------

def result_message(result, *, kind: str, source: str, header: dict | None = None, file: str | None = None,
                   queued_ms: float = 0.0) -> dict:
    """The full result of a recognition: Result.to_dict() and where the input came from.

    kind is "path" or "image"; source the path as received, or the image topic; header the input
    image's header (None for paths); file the real path read.
    """
    d = result.to_dict()
    d["timings_ms"] = dict(d["timings_ms"], queued=round(queued_ms, 3))
    return {"ok": True, "input": kind, **d, "source": source, "file": file, "header": header, "error": None}


def error_message(error: StepError, *, kind: str, source: str, header: dict | None = None,
                  queued_ms: float = 0.0) -> dict:
    """What emrec/result carries when an input could not be recognised."""
    return {"ok": False, "input": kind, "source": source, "file": None, "header": header, "emotion": None,
            "timings_ms": {"queued": round(queued_ms, 3)}, "error": error.to_dict()}


def to_json(message: dict) -> str:
    return json.dumps(message, separators=(",", ":"))


# --- drop, don't queue ---------------------------------------------------------------------------

@dataclass(frozen=True)
class PathRequest:
    text: str
    received: float


@dataclass(frozen=True)
class ImageRequest:
    frame: ImageFrame
    source: str
    received: float


#: Returned by Mailbox.get once the mailbox is closed.
CLOSED = object()


class Mailbox:
    """The work waiting for the recognition thread.

    Paths wait in order, at most `path_depth` (the oldest is dropped beyond); of camera images only
    the newest waits, a newer one replaces it. Paths go first: they are requests someone waits for.
    """

    def __init__(self, path_depth: int = PATH_QUEUE_DEPTH):
        self._cond = threading.Condition()
        self._paths: deque[PathRequest] = deque()
        self._path_depth = path_depth
        self._image: ImageRequest | None = None
        self._closed = False

    def put_path(self, request: PathRequest) -> PathRequest | None:
        """Queue a path; returns the oldest waiting path if it had to be dropped for it."""
        with self._cond:
            dropped = self._paths.popleft() if len(self._paths) >= self._path_depth else None
            self._paths.append(request)
            self._cond.notify()
            return dropped

    def put_image(self, request: ImageRequest) -> bool:
        """Make `request` the image to recognise next; True if it replaced one not yet recognised."""
        with self._cond:
            replaced = self._image is not None
            self._image = request
            self._cond.notify()
            return replaced

    def get(self, timeout: float | None = None):
        """The next request, None after `timeout` seconds without one, CLOSED once closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._closed or self._paths or self._image is not None, timeout)
            if self._closed:
                return CLOSED
            if self._paths:
                return self._paths.popleft()
            request, self._image = self._image, None
            return request

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._paths) + (self._image is not None)


class RateMeter:
    """Counts recognitions and dropped images; every `interval` seconds, a log line of the rate."""

    def __init__(self, interval: float, clock: Callable[[], float] = time.monotonic):
        self.interval = interval
        self._clock = clock
        self._reset(clock())

    def _reset(self, now: float) -> None:
        self._start, self._done, self._failed, self._dropped, self._busy_ms = now, 0, 0, 0, 0.0

    def count(self, ms: float, ok: bool = True) -> None:
        self._done += 1
        self._failed += not ok
        self._busy_ms += ms

    def drop(self, n: int = 1) -> None:
        self._dropped += n

    def report(self) -> str | None:
        """The rate line when `interval` has passed and anything happened, else None."""
        now = self._clock()
        elapsed = now - self._start
        if self.interval <= 0 or elapsed < self.interval:
            return None
        if not (self._done or self._dropped):
            self._reset(now)
            return None
        mean = self._busy_ms / self._done if self._done else 0.0
        failed = f" ({self._failed} failed)" if self._failed else ""
        line = (f"processed {self._done} input{'s' * (self._done != 1)}{failed} in {elapsed:.1f} s: {self._done / elapsed:.2f}/s, "
                f"{mean:.0f} ms each; {self._dropped} camera images dropped while busy")
        self._reset(now)
        return line


class Throttle:
    """Lets one log line a `period` through per key, and counts the ones held back."""

    def __init__(self, period: float = IMAGE_WARNING_PERIOD_S, clock: Callable[[], float] = time.monotonic):
        self.period = period
        self._clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def allow(self, key: str) -> tuple[bool, int]:
        """(log it?, how many of this key were held back since the last one logged)."""
        now = self._clock()
        if len(self._last) > 1000:  # reasons can name sizes: don't let the keys grow without bound
            self._last.clear()
            self._held.clear()
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            self._held[key] = self._held.get(key, 0) + 1
            return False, 0
        self._last[key] = now
        return True, self._held.pop(key, 0)


# --- the worker: recognise, publish, log ---------------------------------------------------------

class Log(Protocol):
    def info(self, message: str) -> None: ...
    def warning(self, message: str) -> None: ...
    def error(self, message: str) -> None: ...


@dataclass(frozen=True)
class Outputs:
    """How the node publishes: the emotion word, the result JSON, the annotated image (or None),
    and, where it serves the GUI beside it, the GUI's feed (the result and the input image)."""

    emotion: Callable[[str], None]
    result: Callable[[str], None]
    image: Callable[[np.ndarray, dict | None], None] | None = None
    feed: Callable[[dict, np.ndarray | None], None] | None = None


class RecognitionWorker:
    """The node's logic: take requests from the mailbox, recognise, publish, keep going."""

    def __init__(self, config: NodeConfig, recognizer, outputs: Outputs, log: Log,
                 clock: Callable[[], float] = time.monotonic):
        self.config = config
        self.recognizer = recognizer
        self.outputs = outputs
        self.log = log
        self._clock = clock
        self.mailbox = Mailbox()
        self.meter = RateMeter(config.rate_log_interval, clock)
        self._throttle = Throttle(IMAGE_WARNING_PERIOD_S, clock)
        self._thread: threading.Thread | None = None

    # called from the middleware's callbacks: never block
    def submit_path(self, text: str) -> None:
        dropped = self.mailbox.put_path(PathRequest(text, self._clock()))
        if dropped is not None:
            self.log.warning(f"more than {PATH_QUEUE_DEPTH} paths waiting; dropped the oldest, {dropped.text!r}")

    def submit_image(self, frame: ImageFrame) -> None:
        if self.mailbox.put_image(ImageRequest(frame, self.config.image_topic, self._clock())):
            self.meter.drop()

    def start(self) -> "RecognitionWorker":
        self._thread = threading.Thread(target=self._run, name="emrec-recognition", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self.mailbox.close()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        # In this thread, where the models are used (the cascade is loaded per thread): the first
        # request's time is then its own, not the start-up's. Requests wait in the mailbox meanwhile.
        try:
            getattr(self.recognizer, "warm_up", lambda: None)()
        except Exception:
            traceback.print_exc()
        while True:
            request = self.mailbox.get(timeout=1.0)
            if request is CLOSED:
                return
            try:
                if request is not None:
                    self.process(request)
                line = self.meter.report()
                if line:
                    self.log.info(line)
            except Exception:  # the log itself failed (shutting down): the thread must not die silently
                traceback.print_exc()

    def process(self, request: PathRequest | ImageRequest) -> dict:
        """Recognise one request and publish what comes of it; returns the emrec/result message."""
        t0 = self._clock()
        queued_ms = (t0 - request.received) * 1000.0
        if isinstance(request, PathRequest):
            kind, source, header = "path", request.text.strip(), None
        else:
            kind, source, header = "image", request.source, request.frame.header
        image = None
        try:
            if kind == "path":
                file = self._check_file(request.text)
                result = self.recognizer.recognize(file)
                image = result.image  # the file as decoded for recognition, for the image outputs
            else:
                file = None
                image = image_to_bgr(request.frame)
                result = self.recognizer.recognize(image)
            message = result_message(result, kind=kind, source=source, header=header, file=file, queued_ms=queued_ms)
        except StepError as exc:
            message = error_message(exc, kind=kind, source=source, header=header, queued_ms=queued_ms)
            self._warn(kind, source, exc)
        except Exception as exc:  # a bug must not stop the node: say so, answer with an error, go on
            err = StepError(STEP_INTERNAL, f"{type(exc).__name__}: {exc}", source if kind == "path" else None)
            message = error_message(err, kind=kind, source=source, header=header, queued_ms=queued_ms)
            self.log.error(f"{kind} {source!r}: {err.reason}\n{traceback.format_exc()}")
        self.meter.count((self._clock() - t0) * 1000.0, ok=message["ok"])
        self._publish(message, image)
        return message

    def _check_file(self, text: str) -> str:
        file = self.config.roots.resolve(text)
        try:
            size = os.stat(file).st_size
        except OSError:
            return file  # the loader names what is wrong (missing, not a file)
        if size > MAX_FILE_BYTES:
            raise StepError(STEP_READ, f"file of {size / 2**20:.0f} MiB; the node reads images up to "
                                       f"{MAX_FILE_BYTES // 2**20} MiB", text.strip())
        return file

    def _warn(self, kind: str, source: str, exc: StepError) -> None:
        if kind == "path":
            self.log.warning(f"path {source!r}: {exc.step} failed: {exc.reason}; published the error on {RESULT_TOPIC}")
            return
        allowed, held = self._throttle.allow(f"{exc.step}: {exc.reason}")
        if allowed:
            more = f" ({held} more like it since the last warning)" if held else ""
            self.log.warning(f"camera image on {source}: {exc.step} failed: {exc.reason}{more}")

    def _publish(self, message: dict, image: np.ndarray | None) -> None:
        try:
            if message["ok"]:
                self.outputs.emotion(message["emotion"])
            self.outputs.result(to_json(message))
            if self.outputs.image is not None and image is not None:
                self.outputs.image(annotate(image, message), message["header"])
            if self.outputs.feed is not None:
                self.outputs.feed(message, image)
        except Exception as exc:  # shutting down, or the middleware refused: the node goes on
            self.log.error(f"could not publish the result of {message['source']!r}: {type(exc).__name__}: {exc}")
