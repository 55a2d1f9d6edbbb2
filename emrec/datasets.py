"""Labelled image sets and person-independent partitions (thesis section 6.2).

A dataset is read from one of four forms (`load_dataset`):

(a) a CSV manifest file with the header ``file,subject,emotion`` (paths relative
    to the manifest's folder, subject may be empty, extra columns ignored);
(b) a folder holding such a ``manifest.csv``;
(c) a folder with one sub-folder per emotion (``neutral/``, ``smiling/`` ...),
    images found recursively below each;
(d) any other folder: images found recursively and labelled by the emotion word
    in their file name, as the thesis did with the RaFD (appendix E: "All
    images should contain the correct emotion label in their name"), e.g.
    ``Rafd090_01_Caucasian_female_happy_frontal.jpg`` (person ``01``).

Images that can't be labelled are never dropped silently: they are listed in
`Dataset.unlabelled` with the reason. Files that aren't images are ignored.

`person_split` makes the person-independent training/test partitions of
Table 6.2 (`THESIS_PARTITIONS`): no person is in both parts and every emotion is
trained and tested in about the same proportion.
"""

from __future__ import annotations

import csv
import os
import re
from collections import Counter
from dataclasses import dataclass, replace
from typing import Iterable, Sequence

import numpy as np

from .errors import DatasetError
from .facs import EMOTIONS, canonical_emotion

#: File name endings read as images (compared case-insensitively).
IMAGE_EXTENSIONS: tuple[str, ...] = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")

#: Training shares of the partitions of Table 6.2 (numbers 1 to 5).
THESIS_PARTITIONS: tuple[float, ...] = (0.40, 0.45, 0.50, 0.55, 0.60)

#: Name of the manifest a dataset folder may hold.
MANIFEST_NAME = "manifest.csv"

#: Values of `Dataset.source`.
SOURCE_MANIFEST = "manifest"
SOURCE_FOLDERS = "folders"
SOURCE_FILE_NAMES = "file names"

#: Number of random subject orders `person_split` tries by default.
DEFAULT_SPLIT_TRIALS = 300

#: RaFD file names: Rafd<angle>_<person>_<ethnicity>_<gender>_<emotion>_<gaze>.jpg
_RAFD_NAME = re.compile(r"^rafd\d+_(\d+)_", re.IGNORECASE)

#: Expressions some databases hold that are not among the seven classes (the RaFD's eighth).
_OTHER_EXPRESSIONS = frozenset({"contempt", "contemptuous"})

_NEEDS_SUBJECTS = (
    "a person-independent split needs the person of each image "
    "(a manifest with a filled 'subject' column, or RaFD file names like "
    "Rafd090_01_Caucasian_female_happy_frontal.jpg)"
)


@dataclass(frozen=True)
class Sample:
    """One labelled image: absolute path, one of EMOTIONS, and the person (None if unknown)."""

    path: str
    emotion: str
    subject: str | None = None

    def __post_init__(self):
        if self.emotion not in EMOTIONS:
            raise DatasetError(f"{self.path}: emotion {self.emotion!r} is not one of {', '.join(EMOTIONS)}")


@dataclass(frozen=True)
class Unlabelled:
    """An image (or manifest row) that could not be given an emotion, and why."""

    path: str
    reason: str


@dataclass(frozen=True)
class Dataset:
    """A labelled image set.

    root : the folder the images were found in (for a manifest: its folder).
    samples : the labelled images, sorted by path.
    unlabelled : images or manifest rows that could not be used, with the reason.
    source : where the labels came from: "manifest", "folders" or "file names".
    manifest : the manifest file read, if any.
    """

    root: str
    samples: tuple[Sample, ...]
    unlabelled: tuple[Unlabelled, ...] = ()
    source: str = SOURCE_FILE_NAMES
    manifest: str | None = None

    def __len__(self) -> int:
        return len(self.samples)

    def __iter__(self):
        return iter(self.samples)

    def __getitem__(self, index: int) -> Sample:
        return self.samples[index]

    @property
    def paths(self) -> list[str]:
        """Image path of each sample (parallel to `samples`)."""
        return [s.path for s in self.samples]

    @property
    def emotions(self) -> list[str]:
        """Emotion label of each sample (parallel to `samples`): the y of training."""
        return [s.emotion for s in self.samples]

    @property
    def subjects(self) -> list[str | None]:
        """Person of each sample (parallel to `samples`), None where unknown."""
        return [s.subject for s in self.samples]

    @property
    def classes(self) -> list[str]:
        """The distinct emotions present, in the order of EMOTIONS."""
        present = {s.emotion for s in self.samples}
        return [e for e in EMOTIONS if e in present]

    @property
    def distinct_subjects(self) -> list[str]:
        """The distinct known persons, sorted."""
        return sorted({s.subject for s in self.samples if s.subject is not None})

    @property
    def has_subjects(self) -> bool:
        """True if every sample knows its person (and there is at least one sample)."""
        return bool(self.samples) and all(s.subject is not None for s in self.samples)

    def counts(self) -> dict[str, int]:
        """Number of samples per emotion, all seven of EMOTIONS in their order (0 if absent)."""
        c = Counter(s.emotion for s in self.samples)
        return {e: c.get(e, 0) for e in EMOTIONS}

    def subset(self, indices: Iterable[int]) -> "Dataset":
        """The dataset of the samples at `indices` (in that order); `unlabelled` is left empty."""
        n = len(self.samples)
        picked = []
        for i in indices:
            j = int(i)
            if not 0 <= j < n:
                raise IndexError(f"sample index {j} out of range for a dataset of {n} samples")
            picked.append(self.samples[j])
        return replace(self, samples=tuple(picked), unlabelled=())

    def summary(self) -> str:
        """One line: size, classes with counts, persons, unlabelled."""
        per = ", ".join(f"{e} {n}" for e, n in self.counts().items() if n)
        persons = len(self.distinct_subjects)
        text = f"{len(self)} images ({per or 'none'}) from {self.source} in {self.root}"
        text += f", {persons} persons" if persons else ", persons unknown"
        if self.unlabelled:
            text += f", {len(self.unlabelled)} not labelled"
        return text


# --------------------------------------------------------------------------- loading


def is_image_file(name: str) -> bool:
    """True if `name` ends in one of IMAGE_EXTENSIONS (any case)."""
    return os.path.splitext(name)[1].lower() in IMAGE_EXTENSIONS


def rafd_subject(file_name: str) -> str | None:
    """The person number of a RaFD file name ('Rafd090_01_..._happy_frontal.jpg' -> '01'), else None."""
    m = _RAFD_NAME.match(os.path.basename(file_name))
    return m.group(1) if m else None


def emotion_from_name(file_name: str) -> tuple[str | None, str]:
    """The emotion named in a file name, or None and the reason it can't be labelled.

    The stem is split on everything that is not a letter and each word is
    passed through canonical_emotion: exactly one distinct emotion labels the
    image; none, or several different ones, leave it unlabelled.
    """
    stem = os.path.splitext(os.path.basename(file_name))[0]
    words = [w for w in re.split(r"[^A-Za-z]+", stem) if w]
    found = []
    for w in words:
        e = canonical_emotion(w)
        if e is not None and e not in found:
            found.append(e)
    if len(found) == 1:
        return found[0], ""
    if len(found) > 1:
        return None, f"the file name names several emotions ({', '.join(found)})"
    other = [w for w in words if w.lower() in _OTHER_EXPRESSIONS]
    if other:
        return None, f"'{other[0]}' is not one of the seven emotions ({', '.join(EMOTIONS)})"
    return None, f"no emotion word in the file name (expected one of {', '.join(EMOTIONS)})"


def image_files_below(folder: str) -> list[str]:
    """Paths of the image files below `folder`, recursively, sorted; hidden entries skipped."""
    found = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for f in filenames:
            if not f.startswith(".") and is_image_file(f):
                found.append(os.path.join(dirpath, f))
    return sorted(found)


def _emotion_folders(folder: str) -> dict[str, str]:
    """Sub-folders of `folder` whose name names an emotion: name -> emotion."""
    out = {}
    with os.scandir(folder) as it:
        for entry in it:
            if entry.is_dir() and not entry.name.startswith("."):
                e = canonical_emotion(entry.name)
                if e is not None:
                    out[entry.name] = e
    return out


def _finish(root: str, samples: list[Sample], unlabelled: list[Unlabelled], source: str,
            manifest: str | None = None) -> Dataset:
    if not samples and not unlabelled:
        where = manifest or root
        what = "lists no images" if manifest else "holds no image files"
        raise DatasetError(
            f"{where} {what} (looked for {', '.join(IMAGE_EXTENSIONS)}"
            + ("" if manifest else f"; expected a {MANIFEST_NAME}, one sub-folder per emotion, or emotion words in file names")
            + ")"
        )
    return Dataset(
        root=root,
        samples=tuple(sorted(samples, key=lambda s: s.path)),
        unlabelled=tuple(sorted(unlabelled, key=lambda u: (u.path, u.reason))),
        source=source,
        manifest=manifest,
    )


def _load_manifest(manifest: str) -> Dataset:
    root = os.path.dirname(manifest)
    try:
        with open(manifest, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"can't read manifest {manifest}: {exc}") from exc
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise DatasetError(f"manifest {manifest} is empty (expected the header file,subject,emotion)")
    header = [c.strip().lower() for c in rows[0]]
    if "file" not in header or "emotion" not in header:
        raise DatasetError(
            f"manifest {manifest} has the columns {', '.join(rows[0])}; it needs a header 'file,subject,emotion'"
        )
    i_file, i_emotion = header.index("file"), header.index("emotion")
    i_subject = header.index("subject") if "subject" in header else None

    samples: list[Sample] = []
    unlabelled: list[Unlabelled] = []
    first_line: dict[str, int] = {}
    for line_no, row in enumerate(rows[1:], start=2):
        cell = lambda i: row[i].strip() if i is not None and i < len(row) else ""  # noqa: E731
        name = cell(i_file).replace("\\", "/")
        where = f"{os.path.basename(manifest)} line {line_no}"
        if not name:
            unlabelled.append(Unlabelled(f"{manifest}:{line_no}", f"{where}: the 'file' column is empty"))
            continue
        path = os.path.normpath(os.path.join(root, name))
        word = cell(i_emotion)
        emotion = canonical_emotion(word) if word else None
        if path in first_line:
            unlabelled.append(Unlabelled(path, f"{where}: listed again (first on line {first_line[path]}); only the first row is used"))
            continue
        first_line[path] = line_no
        if not os.path.isfile(path):
            unlabelled.append(Unlabelled(path, f"{where}: the file does not exist"))
        elif not is_image_file(path):
            unlabelled.append(Unlabelled(path, f"{where}: not an image file ({', '.join(IMAGE_EXTENSIONS)})"))
        elif emotion is None:
            unlabelled.append(Unlabelled(
                path,
                f"{where}: " + (f"unknown emotion {word!r}" if word else "the 'emotion' column is empty")
                + f" (expected one of {', '.join(EMOTIONS)})",
            ))
        else:
            samples.append(Sample(path, emotion, cell(i_subject) or None))
    return _finish(root, samples, unlabelled, SOURCE_MANIFEST, manifest)


def _load_folders(root: str, folders: dict[str, str]) -> Dataset:
    samples: list[Sample] = []
    unlabelled: list[Unlabelled] = []
    for path in image_files_below(root):
        top = os.path.relpath(path, root).split(os.sep)[0]
        if top not in folders:
            if top == os.path.basename(path):
                reason = "not inside an emotion folder"
            else:
                reason = f"in folder '{top}', which names none of the emotions ({', '.join(EMOTIONS)})"
            unlabelled.append(Unlabelled(path, reason))
            continue
        emotion = folders[top]
        named, _ = emotion_from_name(path)
        if named is not None and named != emotion:
            unlabelled.append(Unlabelled(path, f"in the '{top}' folder ({emotion}) but the file name says {named}"))
            continue
        samples.append(Sample(path, emotion, rafd_subject(path)))
    return _finish(root, samples, unlabelled, SOURCE_FOLDERS)


def _load_file_names(root: str) -> Dataset:
    samples: list[Sample] = []
    unlabelled: list[Unlabelled] = []
    for path in image_files_below(root):
        emotion, reason = emotion_from_name(path)
        if emotion is None:
            unlabelled.append(Unlabelled(path, reason))
        else:
            samples.append(Sample(path, emotion, rafd_subject(path)))
    return _finish(root, samples, unlabelled, SOURCE_FILE_NAMES)


def load_dataset(path: str | os.PathLike, use_manifest: bool = True) -> Dataset:
    """Read a labelled image set from a manifest, emotion folders or file names.

    `path` is a CSV manifest, or a folder: with a manifest.csv it is used (unless
    `use_manifest` is False); with sub-folders named after emotions the folder
    names label the images below them; otherwise the emotion word in each file
    name does. The person comes from the manifest's subject column or from RaFD
    file names (``Rafd090_01_...`` -> ``01``), else it is None.

    Raises DatasetError if the path doesn't exist, a manifest is malformed, or
    no image is found at all.
    """
    p = os.path.abspath(os.fspath(path))
    if not os.path.exists(p):
        raise DatasetError(f"dataset path does not exist: {p}")
    if os.path.isfile(p):
        if not p.lower().endswith(".csv"):
            raise DatasetError(f"{p} is a file but not a CSV manifest; give a manifest.csv or a folder of images")
        return _load_manifest(p)
    if not os.path.isdir(p):
        raise DatasetError(f"{p} is neither a folder nor a manifest file")
    manifest = os.path.join(p, MANIFEST_NAME)
    if use_manifest and os.path.isfile(manifest):
        return _load_manifest(manifest)
    folders = _emotion_folders(p)
    if folders:
        return _load_folders(p, folders)
    return _load_file_names(p)


# --------------------------------------------------------------------------- partitions


def _as_samples(dataset_or_samples: Dataset | Sequence[Sample]) -> tuple[Sample, ...]:
    if isinstance(dataset_or_samples, Dataset):
        return dataset_or_samples.samples
    return tuple(dataset_or_samples)


def group_labels(samples: Dataset | Sequence[Sample]) -> list[str]:
    """The person of each sample, for grouped cross-validation (e.g. sklearn GroupKFold).

    Raises DatasetError if any sample's person is unknown.
    """
    samples = _as_samples(samples)
    missing = [s.path for s in samples if s.subject is None]
    if missing:
        raise DatasetError(f"{len(missing)} of {len(samples)} images have no person (e.g. {missing[0]}): {_NEEDS_SUBJECTS}")
    return [s.subject for s in samples]  # type: ignore[misc]


def person_split(
    dataset_or_samples: Dataset | Sequence[Sample],
    train_fraction: float,
    seed: int = 0,
    trials: int = DEFAULT_SPLIT_TRIALS,
) -> tuple[list[int], list[int]]:
    """Person-independent training/test split of sample indices (thesis section 6.2).

    No person has images in both parts; about `train_fraction` of the images are
    for training, and each emotion's training share is kept close to it, as the
    thesis ensured "that every emotion is trained and tested with equal quantity".

    `trials` random orders of the persons are drawn from a numpy Generator seeded
    with `seed`; for each, persons are added to training until the image count
    reaches the fraction (stopping before or after the person that crosses it,
    whichever is nearer). The order whose per-emotion training shares deviate
    least from the fraction (sum of squared deviations) wins, ties broken by the
    deviation of the total share, then by the first found. Both parts get at
    least one person.

    Returns (train indices, test indices), each sorted ascending.
    """
    samples = _as_samples(dataset_or_samples)
    fraction = float(train_fraction)
    if not 0.0 < fraction < 1.0:
        raise DatasetError(f"train_fraction must be between 0 and 1 (exclusive), got {train_fraction}")
    if int(trials) < 1:
        raise DatasetError(f"trials must be at least 1, got {trials}")
    subjects_of = group_labels(samples)
    persons = sorted(set(subjects_of))
    if len(persons) < 2:
        raise DatasetError(
            f"a person-independent split needs images of at least 2 persons, found {len(persons)}"
        )
    classes = sorted({s.emotion for s in samples}, key=EMOTIONS.index)
    p_index = {p: i for i, p in enumerate(persons)}
    e_index = {e: i for i, e in enumerate(classes)}
    per_person = np.zeros((len(persons), len(classes)), dtype=np.int64)
    for s, p in zip(samples, subjects_of):
        per_person[p_index[p], e_index[s.emotion]] += 1
    class_totals = per_person.sum(axis=0).astype(np.float64)
    n_images = float(class_totals.sum())
    target = fraction * n_images

    rng = np.random.default_rng(seed)
    best_key: tuple[float, float] | None = None
    best_train: np.ndarray | None = None
    for _ in range(int(trials)):
        order = rng.permutation(len(persons))
        cum = np.cumsum(per_person[order], axis=0)  # row k: images of the first k+1 persons
        totals = cum.sum(axis=1)
        k = int(np.searchsorted(totals, target))  # first prefix reaching the target
        k = min(k, len(persons) - 1)
        if k > 0 and abs(totals[k - 1] - target) <= abs(totals[k] - target):
            k -= 1
        k = min(max(k, 0), len(persons) - 2)  # keep at least one person on each side
        shares = cum[k] / class_totals
        key = (float(np.sum((shares - fraction) ** 2)), abs(float(totals[k]) / n_images - fraction))
        if best_key is None or key < best_key:
            best_key, best_train = key, order[: k + 1]
    train_persons = {persons[i] for i in best_train}  # type: ignore[union-attr]
    train = [i for i, p in enumerate(subjects_of) if p in train_persons]
    test = [i for i, p in enumerate(subjects_of) if p not in train_persons]
    return train, test


def thesis_partitions(
    dataset_or_samples: Dataset | Sequence[Sample], seed: int = 0, trials: int = DEFAULT_SPLIT_TRIALS
) -> list[tuple[float, list[int], list[int]]]:
    """The five partitions of Table 6.2: (training share, train indices, test indices) each."""
    return [(f, *person_split(dataset_or_samples, f, seed=seed, trials=trials)) for f in THESIS_PARTITIONS]
