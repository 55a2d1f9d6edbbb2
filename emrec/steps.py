"""Images of every step (the GUI's detailed view, section 5.3, and the thesis's output folder), and
the input annotated with the answer (annotate: `emrec recognize --annotate`, the ROS node's image).

Colours follow Figures 5.17 and 5.18: upper components purple, lower components blue, wrinkles
yellow in orange wrinkle zones, the division line red, contours not used green.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .acquisition import Face
from .contours import ContourResult
from .imageio import to_bgr8, write_image_atomic
from .points import FeaturePoints
from .regions import REGIONS, ROI1_COMPONENTS, ROI2_COMPONENTS, Rect

PURPLE, BLUE, YELLOW, ORANGE, RED, GREEN, WHITE, CYAN = (
    (200, 60, 160), (230, 120, 20), (0, 230, 255), (0, 140, 255), (0, 0, 255), (0, 200, 0), (255, 255, 255), (255, 255, 0),
)

#: File names of the step images, in pipeline order.
STEP_NAMES = (
    "01_input", "02_face_detection", "03_roi1", "03_roi2", "04_canny_closing_roi1", "04_canny_closing_roi2",
    "05_contours_roi1", "05_contours_roi2", "06_permitted_roi1", "06_permitted_roi2",
    "07_components_wrinkles_roi1", "07_components_wrinkles_roi2", "08_feature_points",
)


def _rect(img: np.ndarray, r: Rect, colour, thickness: int = 1, dy: float = 0) -> None:
    x, y, w, h = r.as_int()
    cv2.rectangle(img, (x, int(y - dy)), (x + w, int(y - dy) + h), colour, thickness)


def _bgr(grey: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def _draw(img: np.ndarray, contours, colour, dy: int = 0) -> None:
    for c in contours:
        cv2.polylines(img, [(c - np.array([0, dy])).reshape(-1, 1, 2).astype(np.int32)], False, colour, 1)


def face_detection_image(image: np.ndarray, face: Face) -> np.ndarray:
    """The input with every detected face (thin) and the chosen face (thick) with its chin
    extension; rotated where the face was aligned."""
    out = image.copy()
    t = max(1, image.shape[1] // 400)
    for b in face.detected:
        cv2.rectangle(out, (b.x, b.y), (b.x + b.w, b.y + b.h), CYAN, t)
    for box, colour, thickness in ((face.box, GREEN, 2 * t), (face.extended_box, RED, t)):
        corners = face.box_corners(box).round().astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [corners], True, colour, thickness)
    return out


def draw_points(img: np.ndarray, points: FeaturePoints, labels: bool = True) -> np.ndarray:
    out = img.copy()
    r = max(2, img.shape[1] // 135)
    for pid, (x, y) in points.coords.items():
        cv2.circle(out, (int(round(x)), int(round(y))), r, RED, -1)
        if labels:
            cv2.putText(out, pid, (int(x) + r + 1, int(y) - r), cv2.FONT_HERSHEY_PLAIN, 0.7 * r / 2, YELLOW, 1, cv2.LINE_AA)
    return out


def step_images(
    image: np.ndarray,
    face: Face,
    contours: ContourResult | None,
    points: FeaturePoints | None,
) -> dict[str, np.ndarray]:
    """Every step's image as {name: BGR array}; steps not reached (a failed image) are left out."""
    out = {"01_input": image, "02_face_detection": face_detection_image(image, face)}
    regions = contours.regions if contours is not None else REGIONS
    split = int(round(regions.split_y))
    halves = {"roi1": (face.grey[:split], 0), "roi2": (face.grey[split:], split)}
    for roi, (grey, dy) in halves.items():
        out[f"03_{roi}"] = _bgr(grey)
    if contours is None:
        return {name: out[name] for name in STEP_NAMES if name in out}
    for roi, (grey, dy) in halves.items():
        out[f"04_canny_closing_{roi}"] = _bgr(contours.edges[roi])
        img = _bgr(grey)
        _draw(img, contours.contours[roi], GREEN, dy)
        out[f"05_contours_{roi}"] = img
        img = _bgr(grey)
        _draw(img, contours.contours[roi], GREEN, dy)
        _draw(img, contours.permitted[roi], PURPLE, dy)
        _rect(img, regions.permitted[roi], RED, 1, dy)
        out[f"06_permitted_{roi}"] = img
        img = _bgr(grey)
        for name in ROI1_COMPONENTS if roi == "roi1" else ROI2_COMPONENTS:
            upper = name.endswith("brow") or name == "nose"
            pts = contours.components.get(name, ())  # none where the contour step stopped at the wrinkles
            for x, y in pts:
                img[int(y) - dy, int(x)] = PURPLE if upper else BLUE
        for z in regions.wrinkles[roi]:
            _rect(img, z, ORANGE, 1, dy)
        _draw(img, contours.wrinkle_contours[roi], YELLOW, dy)
        xs = np.arange(img.shape[1])
        line = regions.brow_eye_line(xs) if roi == "roi1" else np.full(len(xs), regions.nose_mouth_y)
        cv2.polylines(img, [np.column_stack([xs, line - dy]).round().astype(np.int32)], False, RED, 1)
        cv2.line(img, (int(regions.centre_x), 0), (int(regions.centre_x), img.shape[0]), RED, 1)
        out[f"07_components_wrinkles_{roi}"] = img
    if points is not None:
        out["08_feature_points"] = draw_points(_bgr(face.grey), points)
    return {name: out[name] for name in STEP_NAMES if name in out}


def write_steps(images: dict[str, np.ndarray], folder: str | Path, stem: str) -> list[Path]:
    """Write step images as folder/stem/NAME.png (atomically) and return the paths."""
    target = Path(folder) / stem
    target.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, img in images.items():
        p = target / f"{name}.png"
        write_image_atomic(p, img)
        paths.append(p)
    return paths


# --- the input annotated with the answer (emrec recognize --annotate, the ROS node's emrec/image) ---

def emotion_label(message: dict) -> str:
    """The closest face's label on the annotated image: the published emotion and, for the
    thesis's stage, its answer by angles beside it (as the thesis shows both); for another stage,
    its probability where it gives one ("happy 87% (single stage)") and that stage's name, so
    that the thesis's answer by angles is not read as that stage's."""
    stage = message.get("emotion_stage", "thesis")
    detail = f"angles: {message['emotion_by_angles']}" if stage == "thesis" else f"{stage} stage"
    sure = f" {message['confidence']:.0%}" if message.get("confidence") is not None else ""
    return f"{message['emotion']}{sure} ({detail}){_fallback_note(message)}"


def other_face_label(face: dict) -> str:
    """Another face's label on the annotated image: its emotion, or the step that failed."""
    return (f"{face['error']['step']} failed" if face.get("error") else face["emotion"]) + _fallback_note(face)


def _fallback_note(face: dict) -> str:
    # A face only the fallback detector found may be occluded (a mask: docs/occlusion.md), as the
    # CLI line and the GUI's status line say too.
    return ", fallback detector" if (face.get("face") or {}).get("detector") == "blazeface" else ""


def au_label(message: dict) -> str | None:
    """The closest face's Action Units by the regional stage, for the line under its box
    ('AU6+12+25', 'no AU' for a relaxed face), or None where the model has no regional stage."""
    regional = (message.get("aus") or {}).get("regional")
    if not regional:
        return None
    aus = sorted({a for roi in ("roi1", "roi2") for a in regional.get(roi, [])})
    return "AU" + "+".join(str(a) for a in aus) if aus else "no AU"


def annotate(image: np.ndarray, message: dict) -> np.ndarray:
    """The input with the face box, the feature points and the emotion (or the error) drawn on it;
    the other faces found as blue boxes with their emotion (or the step that failed).

    message: Result.to_dict() with "ok": True, or {"ok": False, "error": StepError.to_dict()}
    (the ROS node's emrec/result message is one; `emrec recognize --annotate` draws the same).
    Under the closest face's box, its Action Units by the regional stage where the model has it
    (au_label): the reason of the answer.
    """
    out = to_bgr8(image).copy()
    t = max(1, out.shape[1] // 400)
    scale = max(0.5, out.shape[1] / 900)
    for face in (message.get("faces") or [])[1:]:  # faces[0] is the closest face, drawn below
        x, y, w, h = face["face"]["box"]
        cv2.rectangle(out, (x, y), (x + w, y + h), (255, 140, 60), t)
        label = other_face_label(face)
        cv2.putText(out, label, _inside(out, label, scale * 0.7, t, (x, max(y - 6 * t, 14 * t))),
                    cv2.FONT_HERSHEY_SIMPLEX, scale * 0.7, (255, 140, 60), t, cv2.LINE_AA)
    if message.get("ok"):
        x, y, w, h = message["face"]["box"]
        cv2.rectangle(out, (x, y), (x + w, y + h), (0, 200, 0), 2 * t)
        for px, py in message["points"].values():
            cv2.circle(out, (int(round(px)), int(round(py))), 2 * t + 1, (0, 0, 255), -1)
        text = emotion_label(message)
        where, colour = _inside(out, text, scale, 4 * t, (x, max(y - 8 * t, 20 * t))), (0, 200, 0)
        aus = au_label(message)
        if aus:  # below the box, or inside its bottom where the box reaches the image's bottom
            below = min(y + h + 26 * t, out.shape[0] - 6 * t)
            _outlined_text(out, aus, _inside(out, aus, scale * 0.8, 4 * t, (x, below)), scale * 0.8, colour, t)
    else:
        err = message["error"]
        text, where, colour = f"{err['step']} failed: {err['reason']}", (8 * t, 24 * t), (0, 0, 255)
    _outlined_text(out, text, where, scale, colour, t)
    return out


def _outlined_text(image: np.ndarray, text: str, at: tuple[int, int], scale: float, colour, thickness: int) -> None:
    """`text` in `colour` over a black outline, readable on any background."""
    cv2.putText(image, text, at, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 4 * thickness, cv2.LINE_AA)
    cv2.putText(image, text, at, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thickness, cv2.LINE_AA)


def _inside(image: np.ndarray, text: str, scale: float, thickness: int, at: tuple[int, int]) -> tuple[int, int]:
    """Where to put `text` (its bottom-left corner) near `at` so that it ends inside the image: a
    face at the right border gets its label moved left, not cut off."""
    (w, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    return max(0, min(at[0], image.shape[1] - w - 2)), at[1]
