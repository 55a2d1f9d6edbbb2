"""`emrec serve`: the web GUI of section 5.3 and its REST API (FastAPI + uvicorn).

Registered by emrec/cli.py through INTERFACE_COMMANDS; FastAPI and uvicorn are imported only
when the command runs.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import sys

from ..cli import add_both_detectors, add_min_face, detector_options
from ..errors import EmrecError

log = logging.getLogger("emrec.web")

#: `--host` values that mean every interface.
ANY_HOST = ("0.0.0.0", "::", "")
#: What a server bound beyond loopback warns of.
PUBLIC_WARNING = "the API has no authentication: anyone who can reach this address can recognise images and train on the data roots"


def is_loopback(host: str) -> bool:
    """True for "localhost" and the loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def allowed_hosts(host: str) -> list[str] | None:
    """Host headers to answer: the loopback names when bound to loopback, else the bind host too;
    None (any) when bound to every interface."""
    from .app import LOOPBACK_HOSTS

    if host in ANY_HOST:
        return None
    return list(LOOPBACK_HOSTS) if is_loopback(host) else [host, *LOOPBACK_HOSTS]


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is not between 0 and 65535")
    return port


def cmd_serve(args) -> int:
    try:
        import uvicorn

        from .app import create_app
    except ModuleNotFoundError as exc:
        raise EmrecError(f"'emrec serve' needs the web extra ({exc.name} is missing): pip install 'emrec[web]'") from None
    if args.max_upload_mb <= 0:
        raise EmrecError("--max-upload-mb must be positive")
    try:
        app = create_app(
            args.model or "default",
            data_roots=args.data_root,
            model_out=args.model_out,
            max_upload_bytes=int(args.max_upload_mb * 1024 * 1024),
            allowed_hosts=allowed_hosts(args.host),
            detector=detector_options(args),
        )
    except ValueError as exc:  # a data root that is not a folder
        raise EmrecError(str(exc)) from None
    service = app.state.service
    if not is_loopback(args.host):
        log.warning("serving on %s: %s", args.host, PUBLIC_WARNING)
    shown = f"[{args.host}]" if ":" in args.host else args.host
    print(f"emrec: starting the GUI at http://{shown}:{args.port}/ (API docs at /docs); "
          f"data roots: {', '.join(service.roots) or 'none'}; training writes {service.model_out}",
          file=sys.stderr, flush=True)
    level = logging.getLogger("emrec").getEffectiveLevel()
    uvicorn.run(app, host=args.host, port=args.port, log_level="info" if level <= logging.INFO else "warning",
                access_log=level <= logging.DEBUG)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    s = subparsers.add_parser(
        "serve", help="the web GUI (the thesis's four views) and REST API",
        description="Serve the GUI of the thesis's section 5.3 (overview, detailed view, training, evaluation) "
                    "at http://HOST:PORT/ and its REST API (OpenAPI at /docs). Server-side paths are confined "
                    "to the --data-root folders.",
    )
    s.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, this machine only)")
    s.add_argument("--port", type=_port, default=8000, help="port (default 8000)")
    s.add_argument("--model", help="model file to serve (default: the shipped model); if it does not exist yet, "
                                   "the service starts untrained and training writes it")
    s.add_argument("--model-out", metavar="FILE",
                   help="file training writes, atomically, keeping the old one as *.previous.json "
                        "(default: the --model file, else ./emrec_model.json)")
    s.add_argument("--data-root", metavar="DIR", action="extend", nargs="+", default=[],
                   help="folder whose images and datasets the API may read (repeatable); none: uploads only")
    s.add_argument("--max-upload-mb", type=float, default=10.0, help="upload size limit in MiB (default 10)")
    add_min_face(s)
    add_both_detectors(s)
    s.set_defaults(func=cmd_serve)
