"""Tests of emrec.datasets: the four dataset forms, labels, persons and partitions."""

from __future__ import annotations

import csv
import os
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec.datasets import (
    IMAGE_EXTENSIONS,
    THESIS_PARTITIONS,
    Dataset,
    Sample,
    Unlabelled,
    emotion_from_name,
    group_labels,
    load_dataset,
    person_split,
    rafd_subject,
    thesis_partitions,
)
from emrec.errors import DatasetError, EmrecError
from emrec.facs import EMOTIONS

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "datasets"
TAIWANESE = SHARED / "taiwanese"
FRL_LONDON = SHARED / "frl_london"


def write_image(path: Path) -> Path:
    """A tiny real image (8x8 gray) at `path`, folders created."""
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full((8, 8), 128, dtype=np.uint8)
    assert cv2.imwrite(str(path), img), path
    return path


def rafd_name(person: int, emotion: str, ethnicity: str = "Caucasian", gender: str = "female") -> str:
    return f"Rafd090_{person:02d}_{ethnicity}_{gender}_{emotion}_frontal.jpg"


def write_manifest(path: Path, rows: list[tuple[str, ...]], header=("file", "subject", "emotion")) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def reasons(ds: Dataset) -> dict[str, str]:
    return {os.path.basename(u.path): u.reason for u in ds.unlabelled}


def balanced_samples(n_persons: int, per_emotion: int = 1, emotions=EMOTIONS) -> list[Sample]:
    return [
        Sample(f"/data/p{p:02d}_{e}_{k}.jpg", e, f"P{p:02d}")
        for p in range(n_persons)
        for e in emotions
        for k in range(per_emotion)
    ]


# --------------------------------------------------------------------------- names


def test_image_extensions_cover_the_usual_formats():
    for ext in ("jpg", "jpeg", "png", "bmp", "tif", "tiff", "pgm", "ppm", "webp"):
        assert "." + ext in IMAGE_EXTENSIONS


def test_rafd_subject_parsing():
    assert rafd_subject("Rafd090_01_Caucasian_female_happy_frontal.jpg") == "01"
    assert rafd_subject("/x/y/RAFD045_57_Moroccan_male_sad_left.JPG") == "57"
    assert rafd_subject("001_03.jpg") is None
    assert rafd_subject("happy_01.jpg") is None


def test_emotion_from_name():
    assert emotion_from_name("Rafd090_01_Caucasian_female_happy_frontal.jpg") == ("happy", "")
    assert emotion_from_name("subject3-SMILING-2.png")[0] == "happy"
    assert emotion_from_name("fear_fearful_07.png")[0] == "fearful"  # two words, one emotion
    e, why = emotion_from_name("happy_or_sad.jpg")
    assert e is None and "several" in why and "happy" in why and "sad" in why
    e, why = emotion_from_name("IMG_0042.jpg")
    assert e is None and "no emotion word" in why
    e, why = emotion_from_name("Rafd090_02_Caucasian_male_contemptuous_frontal.jpg")
    assert e is None and "contemptuous" in why and "not one of the seven" in why


def test_sample_rejects_unknown_emotion():
    with pytest.raises(DatasetError):
        Sample("/x.jpg", "contemptuous", None)
    assert issubclass(DatasetError, EmrecError)


# --------------------------------------------------------------------------- (d) file names


def test_file_names_form_with_rafd_names(tmp_path):
    for person in (1, 2):
        for emotion in ("happy", "sad", "neutral"):
            write_image(tmp_path / "sub" / rafd_name(person, emotion))
    write_image(tmp_path / rafd_name(3, "contemptuous", "Moroccan", "male"))
    write_image(tmp_path / "IMG_0001.png")
    write_image(tmp_path / "angry_vs_disgusted.bmp")
    write_image(tmp_path / "other_person_surprise.PNG")  # no RaFD name -> subject unknown
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / "Rafd090_09_Caucasian_female_happy_frontal.tem").write_text("landmarks")

    ds = load_dataset(tmp_path)
    assert ds.source == "file names"
    assert ds.root == str(tmp_path)
    assert len(ds) == 7
    assert ds.counts() == {**{e: 0 for e in EMOTIONS}, "happy": 2, "sad": 2, "neutral": 2, "surprised": 1}
    assert list(ds.counts()) == list(EMOTIONS)
    assert ds.classes == ["happy", "surprised", "sad", "neutral"]
    assert all(os.path.isabs(s.path) for s in ds.samples)
    assert [s.path for s in ds.samples] == sorted(s.path for s in ds.samples)
    by_name = {os.path.basename(s.path): s for s in ds.samples}
    assert by_name[rafd_name(1, "happy")].subject == "01"
    assert by_name[rafd_name(2, "sad")].emotion == "sad"
    assert by_name["other_person_surprise.PNG"] == Sample(
        str(tmp_path / "other_person_surprise.PNG"), "surprised", None
    )
    assert ds.distinct_subjects == ["01", "02"]
    assert not ds.has_subjects  # one image without a person

    why = reasons(ds)
    assert set(why) == {rafd_name(3, "contemptuous", "Moroccan", "male"), "IMG_0001.png", "angry_vs_disgusted.bmp"}
    assert "contemptuous" in why[rafd_name(3, "contemptuous", "Moroccan", "male")]
    assert "no emotion word" in why["IMG_0001.png"]
    assert "several" in why["angry_vs_disgusted.bmp"]
    assert all(isinstance(u, Unlabelled) for u in ds.unlabelled)
    # non-image files are neither samples nor unlabelled
    listed = {os.path.basename(p) for p in ds.paths} | set(why)
    assert "notes.txt" not in listed and not any(n.endswith(".tem") for n in listed)


def test_all_rafd_dataset_has_subjects_and_splits(tmp_path):
    for person in range(1, 5):
        for emotion in EMOTIONS:
            write_image(tmp_path / rafd_name(person, emotion))
    ds = load_dataset(tmp_path)
    assert ds.has_subjects and len(ds) == 28 and not ds.unlabelled
    assert group_labels(ds) == ds.subjects
    train, test = person_split(ds, 0.5, seed=0)
    assert {ds[i].subject for i in train}.isdisjoint({ds[i].subject for i in test})
    assert len(train) == 14


# --------------------------------------------------------------------------- (c) folders


def test_emotion_folders_form(tmp_path):
    write_image(tmp_path / "neutral" / "001_03.jpg")
    write_image(tmp_path / "neutral" / "002_03.jpg")
    write_image(tmp_path / "smiling" / "001_08.jpg")
    write_image(tmp_path / "smiling" / "deeper" / "002_08.png")  # recursive below the emotion folder
    write_image(tmp_path / "Fear" / rafd_name(5, "fearful"))  # folder name any case, RaFD subject
    write_image(tmp_path / "sad" / rafd_name(6, "happy"))  # folder and file name disagree
    write_image(tmp_path / "contempt" / "003_05.jpg")  # not an emotion folder
    write_image(tmp_path / "loose.jpg")  # outside every emotion folder
    (tmp_path / "neutral" / "001_03.tem").write_text("189 points")

    ds = load_dataset(tmp_path)
    assert ds.source == "folders"
    assert {e: n for e, n in ds.counts().items() if n} == {"neutral": 2, "happy": 2, "fearful": 1}
    by_name = {os.path.basename(s.path): s for s in ds.samples}
    assert by_name["001_03.jpg"].subject is None  # plain numbers are not a known naming scheme
    assert by_name["002_08.png"].emotion == "happy"
    assert by_name[rafd_name(5, "fearful")].subject == "05"
    why = reasons(ds)
    assert set(why) == {rafd_name(6, "happy"), "003_05.jpg", "loose.jpg"}
    assert "file name says happy" in why[rafd_name(6, "happy")]
    assert "contempt" in why["003_05.jpg"]
    assert "not inside an emotion folder" in why["loose.jpg"]


# --------------------------------------------------------------------------- (a), (b) manifests


def test_manifest_file_form(tmp_path):
    write_image(tmp_path / "img" / "a.jpg")
    write_image(tmp_path / "img" / "b.png")
    write_image(tmp_path / "img" / "c.jpg")
    write_image(tmp_path / "img" / "d.jpg")
    manifest = write_manifest(
        tmp_path / "labels.csv",
        [
            ("img/a.jpg", "P1", "happy", "x"),
            ("img/b.png", "", "Surprise", "y"),  # empty subject, alias emotion
            ("img/missing.jpg", "P2", "sad", ""),
            ("img/c.jpg", "P2", "contemptuous", ""),
            ("img/d.jpg", " P3 ", "angry", ""),
            ("img/a.jpg", "P1", "happy", ""),  # listed twice
        ],
        header=("file", "subject", "emotion", "extra"),
    )
    ds = load_dataset(manifest)
    assert ds.source == "manifest"
    assert ds.manifest == str(manifest)
    assert ds.root == str(tmp_path)
    assert [(os.path.basename(s.path), s.emotion, s.subject) for s in ds.samples] == [
        ("a.jpg", "happy", "P1"),
        ("b.png", "surprised", None),
        ("d.jpg", "angry", "P3"),
    ]
    assert ds.samples[0].path == str(tmp_path / "img" / "a.jpg")
    why = {os.path.basename(u.path): u.reason for u in ds.unlabelled}
    assert "does not exist" in why["missing.jpg"] and "line 4" in why["missing.jpg"]
    assert "unknown emotion 'contemptuous'" in why["c.jpg"]
    assert "listed again" in why["a.jpg"]
    assert ds.distinct_subjects == ["P1", "P3"] and not ds.has_subjects


def test_folder_with_manifest_uses_it(tmp_path):
    # The file names would say otherwise: the manifest wins.
    write_image(tmp_path / "happy" / "x_sad.jpg")
    write_manifest(tmp_path / "manifest.csv", [("happy/x_sad.jpg", "S1", "disgusted")])
    ds = load_dataset(tmp_path)
    assert ds.source == "manifest"
    assert [(s.emotion, s.subject) for s in ds.samples] == [("disgusted", "S1")]
    ds2 = load_dataset(tmp_path, use_manifest=False)
    assert ds2.source == "folders" and ds2.unlabelled  # folder happy vs. file name sad


def test_manifest_without_subject_column(tmp_path):
    write_image(tmp_path / "a.jpg")
    ds = load_dataset(write_manifest(tmp_path / "m.csv", [("a.jpg", "neutral")], header=("File", "Emotion")))
    assert ds.samples == (Sample(str(tmp_path / "a.jpg"), "neutral", None),)


def test_manifest_errors(tmp_path):
    bad = write_manifest(tmp_path / "bad.csv", [("a.jpg", "happy")], header=("path", "label"))
    with pytest.raises(DatasetError, match="file,subject,emotion"):
        load_dataset(bad)
    empty = write_manifest(tmp_path / "empty.csv", [])
    with pytest.raises(DatasetError, match="lists no images"):
        load_dataset(empty)
    blank = tmp_path / "blank.csv"
    blank.write_text("")
    with pytest.raises(DatasetError, match="empty"):
        load_dataset(blank)
    not_csv = tmp_path / "a.txt"
    not_csv.write_text("x")
    with pytest.raises(DatasetError, match="not a CSV manifest"):
        load_dataset(not_csv)


# --------------------------------------------------------------------------- errors


def test_missing_path_raises(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path / "nowhere")


def test_empty_folder_raises(tmp_path):
    with pytest.raises(DatasetError, match="no image files"):
        load_dataset(tmp_path)
    (tmp_path / "readme.txt").write_text("only text")
    (tmp_path / "sub").mkdir()
    with pytest.raises(DatasetError, match="no image files"):
        load_dataset(tmp_path)


def test_only_unlabelled_images_is_not_an_error(tmp_path):
    write_image(tmp_path / "IMG_1.jpg")
    ds = load_dataset(tmp_path)
    assert len(ds) == 0 and len(ds.unlabelled) == 1


# --------------------------------------------------------------------------- Dataset helpers


def test_dataset_helpers_and_subset():
    samples = tuple(balanced_samples(3))
    ds = Dataset("/data", samples, (Unlabelled("/data/x.jpg", "why"),), "manifest")
    assert len(ds) == 21
    assert ds.emotions == [s.emotion for s in samples]
    assert ds.subjects == [s.subject for s in samples]
    assert ds.distinct_subjects == ["P00", "P01", "P02"]
    assert ds.has_subjects
    assert ds.counts() == {e: 3 for e in EMOTIONS}
    sub = ds.subset([2, 0])
    assert sub.samples == (samples[2], samples[0])
    assert sub.root == ds.root and sub.source == ds.source and sub.unlabelled == ()
    assert ds.subset(np.array([1]))[0] == samples[1]
    with pytest.raises(IndexError):
        ds.subset([21])
    with pytest.raises(IndexError):
        ds.subset([-1])
    assert "21 images" in ds.summary() and "3 persons" in ds.summary()


def test_group_labels_needs_subjects():
    samples = balanced_samples(2)
    assert group_labels(samples) == [s.subject for s in samples]
    with pytest.raises(DatasetError, match="person"):
        group_labels(samples + [Sample("/data/u.jpg", "happy", None)])


# --------------------------------------------------------------------------- person_split


def test_thesis_partitions_constant():
    assert THESIS_PARTITIONS == (0.40, 0.45, 0.50, 0.55, 0.60)


def test_person_split_basic_properties():
    samples = balanced_samples(20, per_emotion=2)
    train, test = person_split(samples, 0.55, seed=3)
    assert sorted(train + test) == list(range(len(samples)))
    assert train == sorted(train) and test == sorted(test)
    assert {samples[i].subject for i in train}.isdisjoint({samples[i].subject for i in test})
    assert len(train) == 11 * 14  # 11 of 20 persons is exactly 55 %
    assert person_split(samples, 0.55, seed=3) == (train, test)
    assert person_split(samples, 0.55, seed=4) != (train, test)


def test_person_split_keeps_one_person_each_side():
    samples = balanced_samples(2)
    for fraction in (0.05, 0.5, 0.95):
        train, test = person_split(samples, fraction, seed=0)
        assert train and test


def test_person_split_balances_emotions():
    # Persons with very different emotion mixes: the best order balances them.
    rng = np.random.default_rng(0)
    samples = []
    for p in range(30):
        for e in EMOTIONS:
            for k in range(int(rng.integers(0, 5))):
                samples.append(Sample(f"/d/{p}_{e}_{k}.jpg", e, f"P{p}"))
    train, _ = person_split(samples, 0.5, seed=1)
    totals = Counter(s.emotion for s in samples)
    trained = Counter(samples[i].emotion for i in train)
    for e in totals:
        assert abs(trained[e] / totals[e] - 0.5) < 0.12, e
    assert abs(len(train) / len(samples) - 0.5) < 0.05
    # more tries can't make it worse than a single random order
    one_train, _ = person_split(samples, 0.5, seed=1, trials=1)
    one = Counter(samples[i].emotion for i in one_train)
    score = lambda c: sum((c[e] / totals[e] - 0.5) ** 2 for e in totals)  # noqa: E731
    assert score(trained) <= score(one)


def test_person_split_errors():
    samples = balanced_samples(3)
    with pytest.raises(DatasetError, match="person-independent split needs the person"):
        person_split(samples + [Sample("/d/u.jpg", "sad", None)], 0.5, seed=0)
    with pytest.raises(DatasetError, match="at least 2 persons"):
        person_split(balanced_samples(1), 0.5, seed=0)
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(DatasetError, match="train_fraction"):
            person_split(samples, bad, seed=0)


def test_thesis_partitions_helper():
    samples = balanced_samples(10)
    parts = thesis_partitions(samples, seed=0)
    assert [f for f, _, _ in parts] == list(THESIS_PARTITIONS)
    for f, train, test in parts:
        assert abs(len(train) / len(samples) - f) <= 0.05 + 1e-9  # 10 persons: 5.5 rounds either way


# --------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def taiwanese() -> Dataset:
    if not (TAIWANESE / "manifest.csv").is_file():
        pytest.skip(f"Taiwanese facial expression set not found at {TAIWANESE} (research-only data, not in the repo)")
    return load_dataset(TAIWANESE / "manifest.csv")


@pytest.fixture(scope="module")
def frl_london() -> Path:
    if not (FRL_LONDON / "neutral").is_dir() or not (FRL_LONDON / "smiling").is_dir():
        pytest.skip(f"Face Research Lab London set not found at {FRL_LONDON}")
    return FRL_LONDON


def test_taiwanese_manifest(taiwanese):
    assert taiwanese.source == "manifest"
    assert len(taiwanese) == 1232
    assert taiwanese.unlabelled == ()
    assert taiwanese.has_subjects
    assert len(taiwanese.distinct_subjects) == 29
    assert "P04" not in taiwanese.distinct_subjects
    assert taiwanese.counts() == {
        "happy": 226, "surprised": 182, "sad": 197, "fearful": 151, "angry": 200, "disgusted": 198, "neutral": 78,
    }
    assert all(os.path.isfile(p) for p in taiwanese.paths[:20])
    # the folder form finds the same manifest
    assert load_dataset(TAIWANESE).samples == taiwanese.samples


@pytest.mark.parametrize("fraction", THESIS_PARTITIONS)
def test_taiwanese_person_split(taiwanese, fraction):
    train, test = person_split(taiwanese, fraction, seed=0)
    assert len(train) + len(test) == len(taiwanese)
    subjects = taiwanese.subjects
    assert {subjects[i] for i in train}.isdisjoint({subjects[i] for i in test})
    assert abs(len(train) / len(taiwanese) - fraction) < 0.03
    totals = taiwanese.counts()
    trained = Counter(taiwanese[i].emotion for i in train)
    for e in EMOTIONS:
        assert abs(trained[e] / totals[e] - fraction) < 0.05, (e, trained[e], totals[e])


def test_taiwanese_split_deterministic_per_seed(taiwanese):
    a = person_split(taiwanese, 0.55, seed=7)
    assert person_split(taiwanese, 0.55, seed=7) == a
    assert person_split(taiwanese, 0.55, seed=8) != a
    assert len(group_labels(taiwanese)) == 1232


def test_frl_london_folders(frl_london):
    ds = load_dataset(frl_london, use_manifest=False)
    assert ds.source == "folders"
    assert {e: n for e, n in ds.counts().items() if n} == {"neutral": 102, "happy": 102}
    assert ds.unlabelled == ()  # the .tem landmark files are not images
    assert all(s.subject is None for s in ds.samples)  # NNN_03.jpg is no RaFD name
    with pytest.raises(DatasetError, match="person-independent split needs the person"):
        person_split(ds, 0.5, seed=0)


def test_frl_london_manifest(frl_london):
    if not (frl_london / "manifest.csv").is_file():
        pytest.skip(f"no manifest.csv in {frl_london}")
    ds = load_dataset(frl_london)
    assert ds.source == "manifest"
    assert {e: n for e, n in ds.counts().items() if n} == {"neutral": 102, "happy": 102}
    assert ds.unlabelled == ()
    assert ds.has_subjects and len(ds.distinct_subjects) == 102
    # each person once neutral and once smiling, the person being the file number
    for s in ds.samples:
        assert os.path.basename(s.path).split("_")[0] == s.subject
    assert Counter(ds.subjects) == {p: 2 for p in ds.distinct_subjects}
    # same images as the folder form, now with persons
    assert sorted(ds.paths) == sorted(load_dataset(frl_london, use_manifest=False).paths)
    train, test = person_split(ds, 0.5, seed=0)
    assert len(train) == len(test) == 102
    assert {ds[i].subject for i in train}.isdisjoint({ds[i].subject for i in test})
