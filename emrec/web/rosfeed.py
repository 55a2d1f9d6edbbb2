"""What the ROS node received, for the web GUI it serves beside it (appendix E.2).

The thesis's GUI was its ROS node: "If a message containing a path of an image is received, the
information 'Image path received via ROS message' appears at the bottom of the GUI. The input
image is shown in the middle." emrec's node recognises every input at once (a robot has no one to
click), and, started with its `gui` parameter, serves the web GUI in the same process: the node
posts each input and the result it published here, and the page (GET /api/ros) shows them.

Thread-safe: the node's recognition thread posts, the server's threads read. Only the last
KEPT events are kept, with their input images (references, not copies: the node never changes
an image after recognising it).
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

#: Events kept (and their input images): the page shows the newest, a camera sends many.
KEPT = 8


@dataclass(frozen=True)
class RosEvent:
    id: int
    received: float  # time.time() when posted
    message: dict  # the node's emrec/result message (common.result_message / error_message)
    image: np.ndarray | None  # the input image (BGR), where the node read one

    def to_dict(self) -> dict:
        return {"id": self.id, "received": self.received, "message": self.message,
                "image": f"api/ros/{self.id}/image.png" if self.image is not None else None}


class RosFeed:
    """The node's recent inputs and answers, newest last, numbered from 1."""

    def __init__(self, kept: int = KEPT):
        self._events: deque[RosEvent] = deque(maxlen=kept)
        self._ids = itertools.count(1)
        self._lock = threading.Lock()

    def post(self, message: dict, image: np.ndarray | None = None) -> int:
        with self._lock:
            event = RosEvent(next(self._ids), time.time(), message, image)
            self._events.append(event)
        return event.id

    def since(self, after: int = 0) -> list[RosEvent]:
        """The kept events numbered after `after`, oldest first."""
        with self._lock:
            return [e for e in self._events if e.id > after]

    def image_png(self, event_id: int) -> bytes | None:
        """An event's input image as PNG, or None where the event is no longer kept or had none."""
        with self._lock:
            event = next((e for e in self._events if e.id == event_id), None)
        if event is None or event.image is None:
            return None
        ok, buf = cv2.imencode(".png", event.image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        return buf.tobytes() if ok else None
