"""`emrec experiment`: a small run of chapter 6 on part of the taiwanese set; the report's files
and numbers (report.md against metrics.json)."""

import csv
import json
import re
import subprocess
import sys

import pytest

from emrec.experiment import Experiment, ExperimentConfig, _human_agreement
from emrec.datasets import load_dataset
from emrec.report import pct, pm

PERSONS = ("P01", "P02", "P03", "P05", "P06", "P07", "P08", "P09", "P10", "P11")


@pytest.fixture(scope="module")
def subset(taiwanese, tmp_path_factory):
    """A manifest (absolute paths, nothing copied) of ten performers, plus their rater labels."""
    folder = tmp_path_factory.mktemp("subset")
    for name in ("manifest.csv", "manifest_extra.csv"):
        with open(taiwanese / name, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["subject"] in PERSONS]
        for r in rows:
            r["file"] = str(taiwanese / r["file"])
        with open(folder / name, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return folder


@pytest.fixture(scope="module")
def report(subset, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    cmd = [sys.executable, "-m", "emrec.cli", "experiment", str(subset), "--out", str(out),
           "--seeds", "2", "--partitions", "0.5,0.6", "--folds", "3", "-q"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    return out, json.loads((out / "metrics.json").read_text()), (out / "report.md").read_text(), done.stdout


def test_every_file_of_the_report_exists(report):
    out, metrics, md, stdout = report
    for name in ("report.md", "report.html", "metrics.json", "accuracy_partitions.png", "roc_all.png",
                 "confusion_distances_50_50.png", "confusion_angles_60_40.png", "roc_50_50.png", "precision_60_40.png",
                 "confusion_distances_lopo.png"):
        assert (out / name).stat().st_size > 0, name
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (out / image).is_file(), image
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == md.count("![")  # images embedded
    assert "report:" in stdout and "leave one person out" in stdout


def test_report_numbers_match_metrics(report):
    _, metrics, md, _ = report
    assert len(metrics["partitions"]) == 2
    for p in metrics["partitions"]:
        assert len(p["runs"]) == 2
        row = next(line for line in md.splitlines() if line.startswith(f"| {p['label']} |"))
        assert pm(p["accuracy"]["distances"]) in row and pm(p["accuracy"]["angles"]) in row
        assert pct(p["human_agreement"]) in row
        for r in p["runs"]:  # person-independent
            assert not set(r["train_persons"]) & set(r["test_persons"])
        # Every pooled confusion matrix appears as a table in report.md.
        for kind in ("distances", "angles"):
            first = p["pooled"][kind]["matrix"][0]
            assert "| happy | " + " | ".join(str(v) for v in first[:7]) in md
    lopo = metrics["leave_one_person_out"]
    assert lopo["n_persons"] == len(PERSONS)
    assert f"accuracy by distances {pct(lopo['accuracy']['distances'])}" in md
    for variant, r in metrics["ablations"]["variants"].items():
        row = next(line for line in md.splitlines() if line.startswith(f"| {variant} |"))
        assert pm(r["accuracy"]["distances"]) in row
    assert "62.09%" in md  # the comparison with the thesis
    n = metrics["dataset"]["n_images"]
    for p in metrics["partitions"]:
        assert p["pooled"]["distances"]["n_images"] == sum(r["n_test"] for r in p["runs"])
    assert lopo["pooled"]["distances"]["n_images"] == n  # every image tested once, failures included


def test_experiment_is_deterministic(subset):
    config = ExperimentConfig(seeds=1, partitions=(0.5,), folds=3, leave_one_person_out=False, ablations=False, n_jobs=1)
    a, b = Experiment(subset, config).run(), Experiment(subset, config).run()
    assert a["partitions"][0]["pooled"] == b["partitions"][0]["pooled"]
    assert a["partitions"][0]["svm_parameters"] == b["partitions"][0]["svm_parameters"]


def test_human_agreement_leaves_neutral_out(subset):
    ds = load_dataset(subset)
    human = {s.path: s.emotion for s in ds.samples}
    human[ds.samples[0].path] = "sad" if ds.samples[0].emotion != "sad" else "happy"
    non_neutral = [s for s in ds.samples if s.emotion != "neutral"]
    expected = 1 - (1 / len(non_neutral) if ds.samples[0].emotion != "neutral" else 0)
    assert _human_agreement(ds, human) == pytest.approx(expected)
