"""The web GUI served beside the emrec node: appendix E.2's `roslaunch emrec start.launch`, after
which "the GUI opens", and its "Image path received via ROS message".

The thesis's GUI was the node. emrec's node and its web GUI (`emrec serve`) are separate, so that a
robot's node needs no web server; the node's `gui` parameter serves the GUI from the node's own
process, on the node's model (the node's recognizer's, shared, not loaded a second time), data
roots and face detection, and posts every input and the result it published to the GUI's feed
(emrec.web.rosfeed), which the Overview shows as it arrives. No ROS import: both nodes use it.
"""

from __future__ import annotations

import threading
import time

from ..web.cli import PUBLIC_WARNING, allowed_hosts, is_loopback
from .common import NodeConfig, ParameterError

#: Seconds the server may take to start listening before the node gives up.
START_TIMEOUT_S = 20.0


class NodeGui:
    """uvicorn serving emrec's web app on a thread of the node's process."""

    def __init__(self, config: NodeConfig, recognizer):
        """recognizer: the node's (make_recognizer); the GUI serves its model."""
        if config.gui is None:
            raise ValueError("the node's gui parameter is not set")
        try:
            import uvicorn

            from ..web.app import create_app
            from ..web.rosfeed import RosFeed
        except ModuleNotFoundError as exc:
            raise ParameterError(f"gui: serving the GUI needs the web extra ({exc.name} is missing): "
                                 "pip install 'emrec[web]'") from None
        self.host, self.port = config.gui
        self.feed = RosFeed()
        try:
            # Training in the GUI writes the model file it serves, as `emrec serve` does, but never
            # a shipped one: that goes to ./emrec_model.json, as `emrec serve` without --model.
            app = create_app(recognizer.model, model_file=recognizer.model_path, data_roots=config.data_roots,
                             detector=recognizer.detector, ros_feed=self.feed, allowed_hosts=allowed_hosts(self.host))
        except ValueError as exc:  # a data root that is not a folder (the node checked it already)
            raise ParameterError(f"gui: {exc}") from None
        self._server = uvicorn.Server(uvicorn.Config(app, host=self.host, port=self.port, log_level="warning",
                                                     access_log=False))
        self._thread = threading.Thread(target=self._server.run, name="emrec-gui", daemon=True)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def public(self) -> bool:
        """Served beyond this machine (not on a loopback address)."""
        return not is_loopback(self.host)

    def describe(self) -> str:
        """The node's log line about the GUI (a warning where it is public, as `emrec serve`'s)."""
        line = f"GUI at {self.url} (the Overview shows each input as it arrives)"
        return f"{line}; {PUBLIC_WARNING}" if self.public else line

    def start(self) -> "NodeGui":
        """Start serving; ParameterError where the address can't be served (in use, not ours)."""
        self._thread.start()
        deadline = time.monotonic() + START_TIMEOUT_S
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise ParameterError(f"gui: could not serve the GUI at {self.host}:{self.port} "
                                     "(the address is in use, or not one of this machine's)")
            time.sleep(0.05)
        return self

    def post(self, message: dict, image) -> None:
        """The worker's Outputs.feed: one input and what the node published for it."""
        self.feed.post(message, image)

    def stop(self, timeout: float = 5.0) -> None:
        self._server.should_exit = True
        if self._thread.is_alive():
            self._thread.join(timeout)
