"""What the web API's routes share, without HTTP: the served model, background jobs, step images.

- One `SerialRecognizer` serves recognition. Training builds a new one and, only once its model
  file is written (atomically, the old file kept as ``*.previous.json``), the service switches to
  it in one assignment; a request in flight keeps the recognizer it started with. A failed training
  leaves the served model and its file untouched.
- Training and evaluation run as `Job`s in a worker thread, one at a time (`Busy` otherwise), with
  progress (done / total, current file or model part) the page polls.
- Step images of the detailed view are kept for the last `KEEP_RECOGNITIONS` recognitions and
  encoded as PNG when first asked for.
"""

from __future__ import annotations

import logging
import os
import shutil
import threading
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from .. import facs
from ..acquisition import DetectorOptions
from ..atomic import write_atomically
from ..datasets import Dataset, load_dataset
from ..constants import EMOTION_STAGES, POINT_BACKENDS
from ..emotion import published_key
from ..errors import DatasetError, EmrecError, ModelError, StepError
from ..imageio import ImageInput, read_image
from ..model import EmrecModel
from ..recognizer import Recognizer, default_model_path
from ..steps import STEP_NAMES
from .roots import DataRoots
from .uploads import DEFAULT_MAX_BYTES, DEFAULT_MAX_PIXELS, decode_upload

log = logging.getLogger("emrec.web")

#: Captions of the step images in the detailed view (section 5.3's list, in its words).
STEP_TITLES: dict[str, str] = {
    "01_input": "Input image",
    "02_face_detection": "Face detection (chosen face green, chin extension red)",
    "03_roi1": "Normalised ROI1 (brows, eyes)",
    "03_roi2": "Normalised ROI2 (nose, mouth)",
    "04_canny_closing_roi1": "Canny + closing, ROI1",
    "04_canny_closing_roi2": "Canny + closing, ROI2",
    "05_contours_roi1": "findContours, ROI1",
    "05_contours_roi2": "findContours, ROI2",
    "06_permitted_roi1": "Permitted zone and contours, ROI1",
    "06_permitted_roi2": "Permitted zone and contours, ROI2",
    "07_components_wrinkles_roi1": "Components and wrinkles, ROI1",
    "07_components_wrinkles_roi2": "Components and wrinkles, ROI2",
    "08_feature_points": "Feature points",
}
assert set(STEP_TITLES) == set(STEP_NAMES), "a step image without a caption"

#: Recognitions whose step images are kept (an 800x800 input keeps about 5 MB of arrays).
KEEP_RECOGNITIONS = 8
#: Finished jobs kept for their status and result.
KEEP_JOBS = 20
#: Unlabelled files listed in a dataset summary (all are counted).
LIST_UNLABELLED = 500

JOB_KINDS = ("training", "evaluation")


class Busy(EmrecError):
    """A job is running; the service runs one at a time."""

    def __init__(self, job: "Job"):
        super().__init__(f"a {job.kind} job ({job.id}) is still running; wait for it to finish")
        self.job = job


class NotFound(EmrecError):
    """No such job, recognition or step image (any more)."""


class RecognitionFailed(EmrecError):
    """A step failed on the image; carries the step images reached, for the detailed view."""

    def __init__(self, error: StepError, reply: dict):
        super().__init__(str(error))
        self.error = error
        self.reply = reply


class SerialRecognizer(Recognizer):
    """A Recognizer whose pipeline runs one image at a time across every recognizer sharing `lock`.

    Recognition requests and the images of a running job take turns image by image, so the
    service stays responsive during a job and one request never slows another down twice; OpenCV
    still uses every core inside each detection. (The core's cascade is per thread and its
    landmark model guards itself, so this is about fairness and memory, not correctness.)
    """

    def __init__(self, model, lock: threading.RLock, **options):
        super().__init__(model, **options)
        self._pipeline_lock = lock

    def analyse(self, image: ImageInput, **kwargs):
        with self._pipeline_lock:
            return super().analyse(image, **kwargs)

    def step_images(self, image: ImageInput):
        with self._pipeline_lock:
            return super().step_images(image)

    def recognize(self, image: ImageInput, **kwargs):
        # Every face of the image in one turn (analyse takes the re-entrant lock again).
        with self._pipeline_lock:
            return super().recognize(image, **kwargs)


@dataclass
class Job:
    """A training or evaluation run in the background, and how far it got."""

    id: str
    kind: str
    dataset: str
    options: dict = field(default_factory=dict)
    state: str = "queued"  # queued -> running -> done | failed
    phase: str = "waiting"
    done: int = 0
    total: int = 0
    current: str | None = None
    result: dict | None = None
    error: str | None = None
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None

    @property
    def active(self) -> bool:
        return self.state in ("queued", "running")

    def progress(self, items: Iterable) -> Iterable:
        """The `progress` wrapper Recognizer.train/evaluate take: counts images as they are read."""
        items = list(items)
        self.total, self.done, self.phase = len(items), 0, "reading images"
        for i, item in enumerate(items):
            self.done, self.current = i, getattr(item, "path", None)
            yield item
        self.done, self.current = len(items), None
        self.phase = "training the SVMs" if self.kind == "training" else "computing the metrics"

    def fit_progress(self, names: Iterable[str]) -> Iterable[str]:
        """The `fit_progress` wrapper of Recognizer.train: counts the model's parts as they are
        fitted, then the images again (what a finished job reports)."""
        names, images = list(names), self.total
        self.total, self.done, self.phase = len(names), 0, "training the SVMs"
        for i, name in enumerate(names):
            self.done, self.current = i, name
            yield name
        self.total = self.done = images
        self.current = None

    def to_dict(self) -> dict:
        end = self.finished or time.time()
        return {
            "id": self.id, "kind": self.kind, "state": self.state, "phase": self.phase,
            "dataset": self.dataset, "options": self.options,
            "progress": {"done": self.done, "total": self.total, "current": self.current},
            "result": self.result, "error": self.error,
            "created": self.created, "started": self.started, "finished": self.finished,
            "elapsed": round(end - self.started, 3) if self.started else 0.0,
        }


def _is_shipped(path: Path) -> bool:
    """One of the models inside the package (training never writes over one)."""
    return path in (default_model_path(p) for p in POINT_BACKENDS)


def _model_info(rec: Recognizer, path: Path | None) -> dict:
    """The served model: its file, what it was trained on, and how the recognizer runs it (its
    backend, alignment and answering stage, as Recognizer reads them from the metadata)."""
    if rec.model is None:
        return {"trained": False, "file": str(path) if path else None}
    meta = rec.model.metadata
    return {"trained": True, "file": str(path) if path else None,
            "shipped_default": path is not None and _is_shipped(path),
            "created": meta.get("created"), "trained_on": meta.get("trained_on"),
            "points": rec.points, "align": rec.align, "emotion_stage": rec.emotion_stage}


def _png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("could not encode a step image as PNG")
    return buf.tobytes()


class StepStore:
    """Step images of the last recognitions, by recognition id; PNG-encoded on first request."""

    def __init__(self, keep: int = KEEP_RECOGNITIONS):
        self.keep = keep
        self._items: OrderedDict[str, dict[str, np.ndarray | bytes]] = OrderedDict()
        self._lock = threading.Lock()

    def put(self, rid: str, images: dict[str, np.ndarray]) -> None:
        with self._lock:
            self._items[rid] = dict(images)
            while len(self._items) > self.keep:
                self._items.popitem(last=False)

    def png(self, rid: str, name: str) -> bytes:
        with self._lock:
            images = self._items.get(rid)
            item = images.get(name) if images is not None else None
        if item is None:
            raise NotFound(f"no step image {name!r} of recognition {rid!r} (only the last {self.keep} recognitions are kept)")
        if isinstance(item, bytes):
            return item
        data = _png(item)
        with self._lock:
            if rid in self._items:
                self._items[rid][name] = data
        return data


class Service:
    """The state behind the API.

    Parameters
    ----------
    model : "default" (the shipped model), a model file, an EmrecModel, or None (untrained).
        A model file that does not exist yet starts the service untrained; training writes it.
    model_file : the file an EmrecModel `model` was loaded from (Recognizer.model_path), where
        known: the served model's file, as if `model` had been that file (the model is shared,
        not loaded again; the ROS node's GUI serves the node's own model so).
    data_roots : folders that server-side paths (images, datasets) must lie in.
    model_out : file training writes; default `model` if that is a file, else ./emrec_model.json.
    detector : the face detection of every recognizer the service makes (the smallest face).
    """

    def __init__(
        self,
        model: str | os.PathLike | EmrecModel | None = "default",
        *,
        data_roots: Iterable[str | os.PathLike] = (),
        model_out: str | os.PathLike | None = None,
        max_upload_bytes: int = DEFAULT_MAX_BYTES,
        max_pixels: int = DEFAULT_MAX_PIXELS,
        detector: DetectorOptions = DetectorOptions(),
        model_file: str | os.PathLike | None = None,
    ):
        self.roots = DataRoots(list(data_roots))
        self.detector = detector
        self.max_upload_bytes = int(max_upload_bytes)
        self.max_pixels = int(max_pixels)
        # Re-entrant: step_images runs analyse inside the same turn.
        self.pipeline_lock = threading.RLock()
        self.model_path: Path | None = None
        if isinstance(model, EmrecModel) or model is None:
            loaded = model
            self.model_path = Path(model_file).resolve() if model_file is not None and model is not None else None
        elif isinstance(model, str) and model == "default":
            self.model_path = default_model_path()
            loaded = EmrecModel.load(self.model_path)
        else:
            self.model_path = Path(model).resolve()
            if self.model_path.exists():
                loaded = EmrecModel.load(self.model_path)
            else:
                log.warning("no model file %s yet: recognition and evaluation are refused until training writes it",
                            self.model_path)
                loaded = None
        if model_out is not None:
            self.model_out = Path(model_out).resolve()
        elif self.model_path is not None and not _is_shipped(self.model_path):
            self.model_out = self.model_path
        else:
            self.model_out = Path("emrec_model.json").resolve()
        # The models loaded before the first request, whose time the Overview shows.
        self.recognizer = SerialRecognizer(loaded, self.pipeline_lock, detector=detector).warm_up()
        self.steps = StepStore()
        self.jobs: OrderedDict[str, Job] = OrderedDict()
        self._jobs_lock = threading.Lock()

    # --- the served model ----------------------------------------------------------------------

    def model_info(self) -> dict:
        return {**_model_info(self.recognizer, self.model_path), "training_writes": str(self.model_out)}

    def _install(self, model: EmrecModel) -> tuple[Path, Path | None]:
        """Write `model` to model_out (atomically, the old file kept) and serve it from now on."""
        previous = None
        target = self.model_out
        if target.exists():
            previous = target.with_name(f"{target.stem}.previous{target.suffix or '.json'}")
            write_atomically(previous, lambda tmp: shutil.copy2(target, tmp))
        model.save(target)
        # One assignment: a request holds either the old recognizer or the new one, never a mix.
        self.recognizer = SerialRecognizer(model, self.pipeline_lock, detector=self.detector)
        self.model_path = target
        return target, previous

    # --- recognition ---------------------------------------------------------------------------

    def decode_upload(self, data: bytes, name: str) -> np.ndarray:
        return decode_upload(data, name, self.max_pixels)

    def read_path(self, raw: str) -> tuple[np.ndarray, str]:
        """An image on the server, by a path inside the data roots: (BGR image, its real path)."""
        path = self.roots.resolve(raw, "image path")
        return read_image(path), str(path)

    def recognize(self, image: np.ndarray, source: str | None, *, steps: bool = False,
                  read_ms: float = 0.0, min_face: float | None = None, both_detectors: bool | None = None) -> dict:
        """The Result of the core as a dict, plus recognition_id, image_size, au_descriptions and,
        with `steps`, step_images (names, captions, URLs relative to the API). min_face: this
        request's smallest face, both_detectors its DetectorOptions.both_detectors (None: the
        service's detector's)."""
        rec = self.recognizer  # this request's model, even if a training swaps it meanwhile
        asked = {k: v for k, v in (("min_face_fraction", min_face), ("both_detectors", both_detectors))
                 if v is not None and v != getattr(rec.detector, k)}
        if asked:
            # The same model and backend, another detector: a recognizer of its own, cheap to make
            # (the model is shared, not loaded; the cascade and dlib's model are per thread / process).
            rec = SerialRecognizer(rec.model, self.pipeline_lock, points=rec.points, align=rec.align,
                                   detector=replace(rec.detector, **asked))
        rid = uuid.uuid4().hex[:16]
        h, w = image.shape[:2]
        try:
            result = rec.recognize(image, steps=steps)
        except StepError as exc:
            exc = exc.with_source(source) if source and not exc.source else exc
            reply = {"recognition_id": rid, "source": source, "image_size": [w, h], "error": exc.to_dict()}
            if steps:
                images, _ = rec.step_images(image)
                reply["step_images"] = self._keep_steps(rid, images)
            raise RecognitionFailed(exc, reply) from None
        reply = result.to_dict()
        reply["source"] = source
        if read_ms:  # the file was decoded here, before the core got the array
            timings = dict(reply["timings_ms"])
            timings["read"] = round(timings.get("read", 0.0) + read_ms, 3)
            timings["total"] = round(timings["total"] + read_ms, 3)
            reply["timings_ms"] = timings
        reply["recognition_id"] = rid
        reply["image_size"] = [w, h]
        reply["au_descriptions"] = {kind: {roi: facs.describe_code(code) for roi, code in codes.items()}
                                    for kind, codes in result.au_codes.items()}
        if steps:
            reply["step_images"] = self._keep_steps(rid, result.steps or {})
        return reply

    def _keep_steps(self, rid: str, images: dict[str, np.ndarray]) -> list[dict]:
        self.steps.put(rid, images)
        return [{"name": n, "title": STEP_TITLES.get(n, n), "url": f"api/recognitions/{rid}/steps/{n}.png",
                 "width": int(images[n].shape[1]), "height": int(images[n].shape[0])}
                for n in STEP_NAMES if n in images]

    # --- datasets and jobs ---------------------------------------------------------------------

    def dataset(self, raw: str) -> Dataset:
        """The labelled set at a path inside the data roots, without files outside them."""
        path = self.roots.resolve(raw, "dataset path")
        return self.roots.confine(load_dataset(path))

    @staticmethod
    def summary(ds: Dataset) -> dict:
        """What the Load button shows: labelled images per emotion, and what could not be labelled."""
        counts = ds.counts()
        return {
            "root": ds.root, "source": ds.source, "manifest": ds.manifest,
            "n_images": len(ds), "per_emotion": counts, "n_persons": len(ds.distinct_subjects),
            "missing_emotions": [e for e, n in counts.items() if n == 0],
            "n_unlabelled": len(ds.unlabelled),
            "unlabelled": [{"file": u.path, "reason": u.reason} for u in ds.unlabelled[:LIST_UNLABELLED]],
        }

    def job(self, job_id: str) -> Job:
        try:
            return self.jobs[job_id]
        except KeyError:
            raise NotFound(f"no job {job_id!r}") from None

    def training_defaults(self) -> dict:
        """What a training makes where the request doesn't say: a model like the one served (its
        backend, alignment and answering stage), so that retraining doesn't silently swap the
        system in use; the thesis's system where none is served (an untrained Recognizer's)."""
        served = self.recognizer
        return {"points": served.points, "align": served.align, "emotion_stage": served.emotion_stage}

    def start_training(self, raw: str, *, fixed: bool = False, grouped: bool = False, folds: int = 10,
                       extra_combinations: bool = True, points: str | None = None, align: bool | None = None,
                       emotion_stage: str | None = None) -> Job:
        ds = self.dataset(raw)
        given = {"points": points, "align": align, "emotion_stage": emotion_stage}
        made = {k: v if given[k] is None else given[k] for k, v in self.training_defaults().items()}
        if made["emotion_stage"] not in EMOTION_STAGES:
            raise ValueError(f"emotion_stage must be one of {', '.join(EMOTION_STAGES)}, not {made['emotion_stage']!r}")
        # Made here, so that an unknown backend is refused before a job starts.
        trainer = SerialRecognizer(None, self.pipeline_lock, points=made["points"], align=made["align"],
                                   detector=self.detector)
        training = {"fixed_parameters": fixed, "grouped": grouped, "folds": folds, "extra_combinations": extra_combinations}

        def work(job: Job) -> dict:
            report = trainer.train(ds, progress=job.progress, fit_progress=job.fit_progress,
                                   emotion_stage=made["emotion_stage"], **training)
            job.phase = "writing the model"
            written, previous = self._install(trainer.model)
            return {"n_images": report.n_images, "n_failed": report.n_failed, "seconds": report.seconds,
                    "per_emotion": trainer.model.metadata["trained_on"]["per_emotion"],
                    "failures": report.failures, "unlabelled": report.unlabelled, "svms": report.svms,
                    "model_file": str(written), "previous_model_file": str(previous) if previous else None,
                    **made}

        return self._start("training", ds, {**training, **made}, work)

    def start_evaluation(self, raw: str) -> Job:
        ds = self.dataset(raw)
        rec = self.recognizer
        if rec.model is None:
            raise ModelError("no model to evaluate: train one first (the Training view)")

        def work(job: Job) -> dict:
            report = rec.evaluate(ds, progress=job.progress)
            out = report.to_dict()
            out["roc_points"] = {k: {c: list(p) for c, p in ev.roc_points().items()}
                                 for k, ev in report.evaluations.items()}
            # Which of the evaluations is the answer the model gives (Result.emotion).
            out["model"] = {**_model_info(rec, self.model_path), "published": published_key(rec.emotion_stage)}
            return out

        return self._start("evaluation", ds, {}, work)

    def _start(self, kind: str, ds: Dataset, options: dict, work: Callable[[Job], dict]) -> Job:
        if not len(ds):
            raise DatasetError(f"{ds.root}: none of its {len(ds.unlabelled)} images could be labelled"
                               + (f" (e.g. {ds.unlabelled[0].path}: {ds.unlabelled[0].reason})" if ds.unlabelled else ""))
        with self._jobs_lock:
            running = next((j for j in self.jobs.values() if j.active), None)
            if running is not None:
                raise Busy(running)
            job = Job(uuid.uuid4().hex[:12], kind, ds.manifest or ds.root, options)
            self.jobs[job.id] = job
            finished = [j for j in self.jobs.values() if not j.active]
            for old in finished[: max(0, len(self.jobs) - KEEP_JOBS)]:
                del self.jobs[old.id]
        thread = threading.Thread(target=self._run, args=(job, work), name=f"emrec-{kind}-{job.id}", daemon=True)
        thread.start()
        return job

    @staticmethod
    def _run(job: Job, work: Callable[[Job], dict]) -> None:
        job.state, job.started = "running", time.time()
        try:
            job.result = work(job)
            job.state, job.phase = "done", "finished"
        except EmrecError as exc:
            job.error, job.state, job.phase = str(exc), "failed", "failed"
        except Exception as exc:  # never leave a job "running" for ever; the traceback goes to the log
            log.exception("%s job %s failed", job.kind, job.id)
            job.error, job.state, job.phase = f"internal error: {type(exc).__name__}: {exc}", "failed", "failed"
        finally:
            job.current = None
            job.finished = time.time()

    def wait_idle(self, timeout: float) -> bool:
        """Wait (bounded) until no job runs; True if idle. For shutting down and for tests."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if not any(j.active for j in list(self.jobs.values())):
                return True
            time.sleep(0.05)
        return False
