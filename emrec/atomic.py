"""Writing files so that no reader and no crash ever sees half of one: the one helper every
output of emrec goes through (models, step images, plots, reports, the batch store)."""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Callable

#: The name a file being written has beside its target (the batch store removes those a killed
#: run left); it keeps the target's suffix, so writers that read the format from it still can.
TMP_PREFIX = ".tmp-"


def fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (a rename, a removal) to the disk, where the system can."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # not supported everywhere (Windows)
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomically(path: str | os.PathLike, write: Callable[[Path], object], *, durable: bool = False) -> Path:
    """Call write(tmp) on a new file beside `path`, then rename it over `path`: `path` is the old
    file (or none) or the whole new one. The folder is made where missing; the temporary file is
    removed whatever happens.

    durable : also flush the file and the folder to the disk, so that a power cut keeps what was
        written (models, the batch store's parts); images and reports don't need it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{TMP_PREFIX}{uuid.uuid4().hex[:8]}-{path.name}")
    try:
        write(tmp)
        if durable:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    if durable:
        fsync_dir(path.parent)
    return path


def write_text_atomically(path: str | os.PathLike, text: str) -> Path:
    """write_atomically of a UTF-8 text (a report, a benchmark's figures as JSON)."""
    return write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
