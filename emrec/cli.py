"""The `emrec` command: recognize, train, evaluate. A thin shell around Recognizer."""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from . import __version__, facs
from .acquisition import TURN_MIN_DEGREES, DetectorOptions, parse_min_face
from .constants import EMOTION_STAGES, POINT_BACKENDS
from .datasets import IMAGE_EXTENSIONS, image_files_below, load_dataset
from .errors import STEP_READ, EmrecError, StepError
from .evaluation import format_report, plot_confusion_matrix, plot_reliability, plot_roc

if TYPE_CHECKING:
    from .recognizer import Recognizer

log = logging.getLogger("emrec")


def _progress(enabled: bool, desc: str, unit: str = "img"):
    if not enabled:
        return None
    from tqdm import tqdm

    return lambda items: tqdm(items, desc=desc, unit=unit, file=sys.stderr, leave=False)


# The recogniser (OpenCV, and for training scikit-learn and skops: 3-4 s to import on a slow
# machine) is imported by the commands that use it, not by the parser: `emrec --help` and a
# mistyped argument answer at once.
def _recognizer(args) -> Recognizer:
    from .recognizer import Recognizer

    return Recognizer(args.model or "default", points=args.points, emotion_stage=args.stage,
                      detector=detector_options(args))


def detector_options(args) -> DetectorOptions:
    """The face detection of a command's --min-face, --no-fallback and --both-detectors (those it has)."""
    both, alone = getattr(args, "both_detectors", False), getattr(args, "no_fallback", False)
    if both and alone:
        raise EmrecError("--both-detectors runs the fallback detector on every image; drop --no-fallback")
    return DetectorOptions(min_face_fraction=args.min_face, fallback=not alone, both_detectors=both)


def min_face_argument(text: str) -> float:
    """argparse type of --min-face: a share of the shorter side in (0, 1]."""
    try:
        return parse_min_face(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_min_face(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--min-face", type=min_face_argument, default=DetectorOptions.min_face_fraction, metavar="SHARE",
                        help="smallest face searched, as a share of the image's shorter side (default "
                             f"{DetectorOptions.min_face_fraction}; 0.1: faces half as large, ~1.8x the time)")


def add_no_fallback(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-fallback", action="store_true",
                        help="the Haar cascade alone, as the thesis detected faces: no fallback detector "
                             "(BlazeFace) where it finds none")


def add_both_detectors(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--both-detectors", action="store_true",
                        help="run the fallback detector (BlazeFace) on every image too and add the faces the cascade "
                             "missed, e.g. a masked or turned person in a group (~1.3x the time of a 1024x681 photo)")


def cmd_recognize(args) -> int:
    from .recognizer import sample_image_path

    for option, folder in (("--steps", args.steps), ("--annotate", args.annotate)):
        if folder:  # an output that can't be written is the command's error, found before any image
            with _writing(option, folder):
                Path(folder).mkdir(parents=True, exist_ok=True)
    rec = _recognizer(args).warm_up()  # each line's time is the image's, the first one's too
    images, empty_folders = _image_inputs(args.images or [str(sample_image_path())], args.json)
    failed = empty_folders
    # The default line is the closest face's (Algorithm 2): the other faces are only recognised
    # where they are printed or drawn.
    max_faces = None if args.json or args.all_faces or args.annotate else 1
    for path, name in images:
        try:
            result = rec.recognize(path, steps=bool(args.steps), max_faces=max_faces)
        except StepError as exc:
            failed += 1
            if args.steps:  # the steps reached still show where it went wrong
                from .steps import write_steps

                reached, _ = rec.step_images(path)
                if reached:
                    with _writing("--steps", args.steps):
                        write_steps(reached, args.steps, name)
            if args.annotate and exc.step != STEP_READ:
                with _writing("--annotate", args.annotate):
                    _write_annotated(path, {"ok": False, "error": exc.to_dict()}, args.annotate, name)
            _print_error(path, exc, args.json)
            continue
        if args.steps:
            from .steps import write_steps

            with _writing("--steps", args.steps):
                write_steps(result.steps, args.steps, name)
        if args.annotate:
            with _writing("--annotate", args.annotate):
                _write_annotated(path, {"ok": True, **result.to_dict()}, args.annotate, name)
        if args.json:
            print(result.to_json())
        elif args.all_faces:
            for i, face in enumerate(result.faces):
                print(f"{path} face {i} {face.face['box']}: {_face_line(face, result.emotion_stage)}")
        else:
            print(f"{path}: {_face_line(result, result.emotion_stage)} {result.timings_ms['total']:.1f} ms")
            for kind in ("distances", "regional"):
                if kind in result.au_codes:
                    d = result.au_codes[kind]
                    log.info("  AUs %s: ROI1 %s; ROI2 %s", "by distances" if kind == "distances" else "of the regions",
                             facs.describe_code(d["roi1"]), facs.describe_code(d["roi2"]))
            fallback = result.detectors.count("blazeface")
            log.info("  face %s of %d found%s; wrinkles %s", result.face["box"], result.faces_found,
                     f" ({fallback} by the fallback detector)" if fallback else "", result.wrinkles)
            log.info("  emotion by stage (%s shown): %s", result.emotion_stage, result.emotions)
    return 1 if failed == len(images) + empty_folders else 0


def _image_inputs(inputs: list[str], as_json: bool) -> tuple[list[tuple[str, str]], int]:
    """The images to recognise, each with the name its --steps / --annotate output takes: a file
    as given (its name without the extension), a folder as the image files below it (sorted,
    hidden ones skipped; named by their path from the folder, folder/sub/name, so that files of the
    same name in two sub-folders stay apart); a name given twice is made distinct (_unique_names).
    A folder holding none gets its error line here; the count of such folders, which count as
    failed inputs, comes second."""
    images: list[tuple[str, str]] = []
    empty = 0
    for item in inputs:
        if not os.path.isdir(item):
            images.append((item, Path(item).stem))
            continue
        found = image_files_below(item)
        if not found:
            empty += 1
            reason = f"a folder with no image files ({', '.join(IMAGE_EXTENSIONS)})"
            _print_error(item, StepError(STEP_READ, reason, item), as_json)
        top = os.path.basename(os.path.abspath(item))
        images.extend((f, Path(top, os.path.relpath(f, item)).with_suffix("").as_posix()) for f in found)
    return _unique_names(images), empty


def _unique_names(images: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The output names made distinct where two inputs would share one (a/face.jpg and b/face.png
    given one by one are both 'face'): the second is 'face-2', the third 'face-3', so that no
    image's --steps or --annotate output overwrites another's."""
    taken: set[str] = set()
    named = []
    for path, name in images:
        unique, n = name, 1
        while unique.lower() in taken:  # lower: the names must stay apart on case-blind file systems too
            n += 1
            unique = f"{name}-{n}"
        taken.add(unique.lower())
        named.append((path, unique))
    return named


@contextmanager
def _writing(option: str, folder: str):
    """An output folder that can't be written (not a folder, no permission, disk full) ends the
    command with one error line naming the option, not a traceback."""
    try:
        yield
    except OSError as exc:
        raise EmrecError(f"{option} {folder}: cannot write there ({exc.strerror or exc})") from None


def _write_annotated(path: str, message: dict, folder: str, name: str) -> None:
    """DIR/<name>.png: the input with the face boxes, points and emotions drawn (steps.annotate)."""
    from .imageio import read_image, write_image_atomic
    from .steps import annotate

    out = Path(folder) / f"{name}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_image_atomic(out, annotate(read_image(path), message))


def _print_error(path: str, exc: StepError, as_json: bool) -> None:
    print(json.dumps({"source": path, "error": exc.to_dict()}) if as_json else f"{path}: error: {exc.step} failed: {exc.reason}")


def _face_line(face, stage: str = "thesis") -> str:
    """'happy (angles: happy) AU codes ROI1 ... ROI2 ...' of a Result or FaceResult, or its error.

    The AU codes are the thesis's ROI SVMs' (by distances, then by angles), then the regional
    stage's where the model has it (emrec.regional: "regional: 6 at 0.30, 1225 at 0.65", each
    with its probability where the model has its temperature, emrec.confidence). Where the published
    emotion is another stage's (stage), the line says so and gives the emotion the thesis's SVMs
    read from those AU codes, so that an answer and AU codes that disagree are not taken for one
    reading ('happy (single stage; thesis: angry, angles: happy) AU codes ...'). Where the stage
    gives probabilities, the answer's comes first ('happy (probability 0.87; single stage; ...').
    """
    if getattr(face, "error", None):
        return f"error: {face.error['step']} failed: {face.error['reason']}"
    d, a = face.au_codes["distances"], face.au_codes["angles"]
    which = "" if stage == "thesis" else f"{stage} stage; thesis: {face.emotions['distances']}, "
    if face.confidence is not None:
        which = f"probability {face.confidence:.2f}; {which}"
    r = face.au_codes.get("regional")
    # Each ROI's regional code with its probability where the model has it ("6 at 0.30").
    sure = face.au_confidence
    regional = ("; regional: " + ", ".join(f"{r[roi]}" + (f" at {sure[roi]:.2f}" if sure else "") for roi in ("roi1", "roi2"))
                if r else "")
    # A face only the fallback detector found is one the cascade couldn't see whole (a mask?):
    # its answer may be read from an occluded face (docs/occlusion.md), so the line says so.
    fallback = "; face found by the fallback detector" if face.face.get("detector") == "blazeface" else ""
    # A face turned further than the cascade finds faces (on its side, upside down; the rotated
    # search's) is read turned upright: said, as the picture was not. The alignment's small
    # levelling of a tilted face is routine, not said.
    turned = face.face.get("rotation", 0.0)
    upright = f"; face turned upright by {turned:g} degrees" if abs(turned) > TURN_MIN_DEGREES else ""
    return (f"{face.emotion} ({which}angles: {face.emotion_by_angles}) "
            f"AU codes ROI1 {d['roi1']} ROI2 {d['roi2']} (angles: {a['roi1']}, {a['roi2']}{regional}){fallback}{upright}")


def _print_unlabelled(ds) -> None:
    if ds.unlabelled:
        print(f"{len(ds.unlabelled)} files could not be labelled and are not used:", file=sys.stderr)
        for u in ds.unlabelled:
            print(f"  {u.path}: {u.reason}", file=sys.stderr)


def _print_failures(failures) -> None:
    if failures:
        print(f"{len(failures)} images failed a pipeline step:", file=sys.stderr)
        for f in failures:
            print(f"  {f['file']}: {f['step']} failed: {f['reason']}", file=sys.stderr)


def cmd_train(args) -> int:
    from .recognizer import Recognizer

    ds = load_dataset(args.data)
    print(f"{len(ds)} labelled images from {ds.root} ({ds.source}); per emotion: {ds.counts()}", file=sys.stderr)
    _print_unlabelled(ds)
    rec = Recognizer(model=None, points=args.points or "contour", align=args.align, detector=detector_options(args))
    report = rec.train(
        ds, grouped=args.grouped, folds=args.folds, seed=args.seed, fixed_parameters=args.fixed,
        extra_combinations=not args.no_extra_combinations, n_jobs=args.jobs,
        progress=_progress(not args.quiet, "features"), emotion_stage=args.stage,
        fit_progress=_progress(not args.quiet, "fitting the SVMs and stages", unit="part"),
    )
    _print_failures(report.failures)
    rec.model.save(args.out)
    print(f"trained on {report.n_images} images in {report.seconds:.1f} s "
          f"({report.seconds / max(report.n_images, 1):.3f} s per image); model written to {args.out}")
    for name, info in report.svms.items():
        cv = f", CV accuracy {info['cv_accuracy']:.3f}" if info["cv_accuracy"] is not None else ""
        print(f"  {name:15s} C={info['C']:<8g} gamma={info['gamma']:<9g} {info['selection']}{cv}")
    for name, c in rec.model.metadata.get("confidence", {}).items():
        print(f"  {name:15s} probabilities at temperature {c['temperature']:.3f}, fitted on {c['folds']} "
              f"{'person-grouped ' if c['grouped'] else ''}held-out folds (log loss {c['held_out_log_loss']:.3f})")
    return 0


def cmd_evaluate(args) -> int:
    from .emotion import published_key

    ds = load_dataset(args.data)
    rec = _recognizer(args).warm_up()  # the time per image is the images', not the start-up's
    if not args.json:
        print(f"{len(ds)} labelled images from {ds.root} ({ds.source})", file=sys.stderr)
    _print_unlabelled(ds)
    report = rec.evaluate(ds, progress=_progress(not args.quiet, "evaluate"))
    if args.plots:
        out = Path(args.plots)
        for kind, ev in report.evaluations.items():
            plot_confusion_matrix(ev, out / f"confusion_{kind}.png", title=f"Confusion matrix, {kind}")
        plot_roc(report.evaluations, out / "roc.png", title="ROC points per emotion")
        if report.calibrations:
            plot_reliability(report.calibrations, out / "reliability.png", title="Probability of the answer against its accuracy")
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
        return 0
    _print_failures(report.failures)
    # Every answer is reported; the one the model gives (Result.emotion) is marked, as in the web
    # GUI's Evaluation view.
    published = published_key(rec.emotion_stage)
    for kind, ev in report.evaluations.items():
        mark = " (the model's answer)" if kind == published else ""
        if kind in report.roi_accuracy:
            print(format_report(ev, title=f"Emotion by {kind} parameters (the thesis's stage){mark}"))
            roi = report.roi_accuracy[kind]
            print(f"AU accuracy by {kind}: ROI1 {roi['roi1']:.2%}, ROI2 {roi['roi2']:.2%}\n")
        else:
            print(format_report(ev, title=f"Emotion by the {kind} stage{mark}") + "\n")
    if "regional" in report.roi_accuracy:
        roi = report.roi_accuracy["regional"]
        print(f"AU accuracy of the regional stage (emrec.regional): ROI1 {roi['roi1']:.2%}, ROI2 {roi['roi2']:.2%}\n")
    for kind, c in report.calibrations.items():
        mark = " (the model's answer)" if kind == published else ""
        what = f"the regional stage's {kind[:4].upper()} codes" if kind.endswith("_regional") else f"the {kind} stage"
        print(f"Probabilities of {what}{mark}: expected calibration error {c.ece:.3f}, log loss "
              f"{c.log_loss:.3f}, mean probability of the answer {c.mean_confidence:.2f} against its accuracy "
              f"{c.accuracy:.2%} ({c.n} faces)\n")
    answer = report.evaluations[published]
    print(f"evaluated {report.n_images} images in {report.seconds:.1f} s "
          f"({report.seconds / max(report.n_images, 1):.3f} s per image); the model's answer "
          f"({rec.emotion_stage} stage): accuracy {answer.accuracy:.2%}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="emrec", description="Facial expression recognition: emotions and FACS Action Units from face images.")
    p.add_argument("--version", action="version", version=f"emrec {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log what the thesis's terminal shows (-vv: every image)")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("recognize", help="recognise the emotion and AU codes of images")
    r.add_argument("images", nargs="*", help="image files or folders (every image below a folder; default: the shipped sample)")
    r.add_argument("--model", help="model file (default: the model shipped with emrec)")
    r.add_argument("--json", action="store_true", help="one JSON result per line, with every face in its \"faces\"")
    r.add_argument("--all-faces", action="store_true",
                   help="one line per face found, largest first (default: the closest face's, Algorithm 2)")
    r.add_argument("--steps", metavar="DIR", help="write the image of every step to DIR/<image name>/ "
                                                  "(an image found in a folder: DIR/<folder>/<its path there>/)")
    r.add_argument("--annotate", metavar="DIR",
                   help="write each input with its faces' boxes, points, emotions and AUs drawn to DIR/<image name>.png "
                        "(named as by --steps)")
    r.add_argument("--points", choices=POINT_BACKENDS, help="feature-point backend (default: the model's)")
    r.add_argument("--stage", choices=EMOTION_STAGES, help="emotion stage whose answer is printed (default: the model's)")
    add_min_face(r)
    add_no_fallback(r)
    add_both_detectors(r)
    r.set_defaults(func=cmd_recognize)

    t = sub.add_parser("train", help="train the five SVMs on a labelled image set")
    t.add_argument("data", help="a folder or manifest.csv: labels from a manifest, emotion folders or file names")
    t.add_argument("--out", required=True, help="model file to write")
    t.add_argument("--folds", type=int, default=10, help="cross-validation folds of the grid search (default 10, as train_auto)")
    t.add_argument("--grouped", action="store_true", help="person-grouped folds: no person in two folds")
    t.add_argument("--fixed", action="store_true", help="no grid search: the C and gamma of the thesis's Table 6.5")
    t.add_argument("--no-extra-combinations", action="store_true", help="train the emotion SVM on Table 5.3's seven rows only")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--points", choices=POINT_BACKENDS, default="contour",
                   help="feature points: the thesis's contours (default) or dlib's 68 landmarks")
    t.add_argument("--align", action="store_true", help="level the eyes by rotating tilted faces (future work, 7.3)")
    t.add_argument("--jobs", type=int, default=None, help="parallel grid-search jobs (default 1)")
    t.add_argument("--stage", choices=EMOTION_STAGES, default="thesis",
                   help="the model's emotion stage: the thesis's third SVM (default), fusion of the ROI SVMs' scores, "
                        "or the single-phase classifier (all three are trained)")
    t.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_min_face(t)
    add_no_fallback(t)
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("evaluate", help="confusion matrix and per-class metrics on a labelled image set")
    e.add_argument("data")
    e.add_argument("--model", help="model file (default: the shipped model)")
    e.add_argument("--json", action="store_true", help="machine-readable metrics")
    e.add_argument("--plots", metavar="DIR", help="write confusion-matrix and ROC images to DIR")
    e.add_argument("--points", choices=POINT_BACKENDS, help="feature-point backend (default: the model's)")
    e.add_argument("--stage", choices=EMOTION_STAGES, help="emotion stage (default: the model's; all are evaluated)")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_min_face(e)
    add_no_fallback(e)
    e.set_defaults(func=cmd_evaluate)

    # The interfaces register their own commands; each keeps its heavy imports (FastAPI, rclpy,
    # Dask) inside its command function, so `emrec recognize` never loads them.
    for module in INTERFACE_COMMANDS:
        try:
            register = importlib.import_module(module).register
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):  # that interface isn't part of this install
                continue
            raise
        register(sub)
    return p


#: Modules with a register(subparsers) function adding `emrec serve`, `emrec ros2` / `ros1`,
#: `emrec batch` and `emrec experiment`.
INTERFACE_COMMANDS = ("emrec.experiment_cli", "emrec.web.cli", "emrec.ros.cli", "emrec.batch.cli")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = logging.WARNING if args.verbose == 0 else logging.INFO if args.verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return args.func(args)
    except EmrecError as exc:
        print(f"emrec: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `emrec ... | head`: the reader left; not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
