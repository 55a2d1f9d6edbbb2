"""Path inputs of the web API, confined to the data roots the server was started with.

A path from a request is either absolute or relative to a data root (tried in the order the roots
were given). It is refused when it

- holds a ``..`` component or a NUL byte (400), even if it would land inside a root;
- lies outside every root, as written or once symbolic links are resolved: a link inside a root
  that points outside all of them is refused like the outside path itself (403);
- does not exist (404), which is only said of paths inside the roots, so that the API can't be
  used to probe for files elsewhere.

Datasets get the same treatment file by file: a manifest may list absolute paths, and a folder may
hold symbolic links; images whose real path is outside the roots are moved to the dataset's
``unlabelled`` list with one reason (whether or not they exist) and are never read.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path, PurePath

from ..datasets import Dataset, Unlabelled
from ..roots import RootFolders, within

#: Reason given for dataset entries whose real path is outside the data roots.
OUTSIDE_REASON = "outside the server's data roots; not used"


class PathRefused(Exception):
    """A request's path can't be used; `status` is the HTTP status to answer with."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


class DataRoots(RootFolders):
    """The folders the API may read from (``--data-root``), resolved once at start-up."""

    def _lexically_inside(self, path: str) -> bool:
        return any(within(path, r) for r in (*self.given, *self.real))

    def resolve(self, raw: str | None, what: str = "path") -> Path:
        """The real path a request's `raw` path names, or PathRefused (400, 403 or 404)."""
        if raw is None or not str(raw).strip():
            raise PathRefused(400, f"no {what} given")
        raw = str(raw).strip()
        if "\x00" in raw:
            raise PathRefused(400, f"the {what} holds a NUL character")
        if ".." in PurePath(raw.replace("\\", "/")).parts:
            raise PathRefused(400, f"'..' is not allowed in the {what}: give a path inside a data root")
        if not self.real:
            raise PathRefused(403, "this server has no data roots: start it with --data-root DIR to use server paths")
        if os.path.isabs(raw):
            candidates = [os.path.normpath(raw)]
            if not self._lexically_inside(candidates[0]):
                raise PathRefused(403, f"{raw} is outside the data roots ({', '.join(self.given)})")
        else:
            candidates = [os.path.normpath(os.path.join(root, raw)) for root in self.given]
        escaped = None
        for candidate in candidates:
            real = os.path.realpath(candidate)
            if not any(within(real, r) for r in self.real):
                escaped = candidate
                continue
            if os.path.exists(real):
                return Path(real)
        if escaped is not None:
            raise PathRefused(403, f"{escaped} leads outside the data roots (a symbolic link); refused")
        where = candidates[0] if len(candidates) == 1 else f"any data root ({', '.join(self.given)})"
        raise PathRefused(404, f"{raw} does not exist" + ("" if len(candidates) == 1 else f" in {where}"))

    def _holds_entry(self, path: str) -> bool:
        # Dataset entries are absolute paths, or "manifest.csv:12" for a manifest row without a file.
        return self.contains(path) or (":" in path and self.contains(path.rsplit(":", 1)[0]))

    def confine(self, dataset: Dataset) -> Dataset:
        """The dataset without the images whose real path is outside the roots (listed as unlabelled)."""
        kept = [s for s in dataset.samples if self.contains(s.path)]
        outside = [Unlabelled(s.path, OUTSIDE_REASON) for s in dataset.samples if not self.contains(s.path)]
        # Why an outside entry is unusable (missing, not an image) is not told: no probing through manifests.
        unlabelled = [u if self._holds_entry(u.path) else Unlabelled(u.path, OUTSIDE_REASON) for u in dataset.unlabelled]
        return replace(
            dataset,
            samples=tuple(kept),
            unlabelled=tuple(sorted([*unlabelled, *outside], key=lambda u: (u.path, u.reason))),
        )

    def defaults(self) -> dict[str, str]:
        """Default inputs of the page: the thesis shows ../training/ and ../evaluation/ (appendix E.2)."""
        if not self.given:
            return {"training": "", "evaluation": ""}
        first = self.given[0]
        pick = lambda *names: next(  # noqa: E731
            (os.path.join(first, n) for n in names if os.path.isdir(os.path.join(first, n))), first)
        return {"training": pick("training", "train"), "evaluation": pick("evaluation", "testing", "test")}
