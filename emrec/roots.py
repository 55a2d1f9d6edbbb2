"""Data roots: the folders a server (the web GUI, the ROS node) may read images from.

Resolved once at start-up; what a request's path may name, and how a refusal is answered, is the
interface's (emrec.web.roots, emrec.ros.common), the folders and the containment test are shared.
"""

from __future__ import annotations

import os
from typing import Iterator, Sequence


def within(path: str, root: str) -> bool:
    """True if `path` is `root` or lies under it (both already absolute and normalised)."""
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


class RootFolders:
    """Folders as given (absolute, ~ expanded, duplicates dropped) and their real paths.

    A given path that is not a folder raises `not_a_folder(path)`, which interfaces override to
    give their own error type.
    """

    def __init__(self, roots: Sequence[str | os.PathLike] = ()):
        self.given: list[str] = []
        self.real: list[str] = []
        for root in roots:
            path = os.path.abspath(os.path.expanduser(os.fspath(root)))
            if not os.path.isdir(path):
                raise self.not_a_folder(path)
            if path not in self.given:
                self.given.append(path)
                self.real.append(os.path.realpath(path))

    @staticmethod
    def not_a_folder(path: str) -> Exception:
        return ValueError(f"data root {path} is not a folder")

    def __bool__(self) -> bool:
        return bool(self.real)

    def __iter__(self) -> Iterator[str]:
        return iter(self.given)

    def contains(self, path: str | os.PathLike) -> bool:
        """True if the real path (symbolic links resolved) of `path` lies in a root."""
        real = os.path.realpath(os.fspath(path))
        return any(within(real, r) for r in self.real)
