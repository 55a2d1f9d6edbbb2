"""emrec batch on real Dask clusters on loopback: a LocalCluster, and a `dask scheduler` with two
`dask worker` processes started here. Results must equal the single-process Recognizer's; a
killed run must resume with every input exactly once; a bad file is a row, never a stop.

The London fixtures (CC BY) are the images; bad files are made in tmp_path; the research-only
taiwanese set is read in place (skipped where absent), never copied.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pa = pytest.importorskip("pyarrow")
distributed = pytest.importorskip("distributed")
import cv2  # noqa: E402
import dask  # noqa: E402
from distributed import Client, LocalCluster  # noqa: E402

from emrec import Recognizer, StepError  # noqa: E402
from emrec.acquisition import DetectorOptions  # noqa: E402
from emrec.batch import BatchError, collect_inputs, iter_recognize, read_results, recognize_many, run_batch  # noqa: E402
from emrec.batch.rows import (STEP_WORKER, TIMING_STAGES, error_row, result_rows, result_schema,  # noqa: E402
                              rows_table, step_error_row)
from emrec.batch.runner import (RecognizerSpec, iter_chunk_rows, prepare_workers, recognize_chunk,  # noqa: E402
                                recognizer_options, to_pandas)
from emrec.batch.store import META_NAME, ResultStore, read_store, store_files  # noqa: E402
from emrec.cli import main  # noqa: E402
from emrec.facs import EMOTIONS  # noqa: E402
from emrec.points import POINT_IDS  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
TIMEOUT = 120


# --------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def recognizer() -> Recognizer:
    return Recognizer()


@pytest.fixture(scope="module")
def schema(recognizer):
    return result_schema(recognizer.model)


@pytest.fixture(scope="module")
def recognised(recognizer, fixture_images):
    """A fixture face the core recognises (which ones do may change with the core)."""
    for p in fixture_images:
        try:
            return p, recognizer.recognize(p)
        except StepError:
            continue
    pytest.fail("the core recognises none of the London fixtures")


def single_process_rows(recognizer, files, source_of=lambda f: f) -> list[dict]:
    """The rows the single-process Recognizer gives (source_of: the image a file stands for)."""
    rows = []
    for f in files:
        try:
            rows += result_rows(f, recognizer.recognize(source_of(f)))
        except StepError as exc:
            rows.append(step_error_row(f, exc))
    return rows


def assert_equal_to_single_process(df, recognizer, schema, files, source_of=lambda f: f) -> None:
    """Every column but the timings equal, row for row, in input order."""
    expected = to_pandas(rows_table(single_process_rows(recognizer, files, source_of), schema))
    got = df.sort_values(["file", "face"], key=lambda s: s.map({f: i for i, f in enumerate(files)}) if s.name == "file" else s)
    timing = [c for c in expected.columns if c.startswith("time_")]
    assert got[timing][got["success"] & (got["face"] == 0)].notna().all().all()  # an image's times, once
    # The scores are rounded to 4 decimals (Result.to_dict), and a worker's BLAS runs on one thread
    # where this process's may not: the last bits differ and can round a score on the boundary the
    # other way (taiwanese 2821c04.jpg's ROI1 1245, -1.00525). One unit of the last place is
    # allowed there; every other column is compared as before.
    scores = [c for c in expected.columns if c.startswith("score_")]
    got, expected = (d.drop(columns=timing).reset_index(drop=True) for d in (got, expected))
    pd.testing.assert_frame_equal(got.drop(columns=scores), expected.drop(columns=scores))
    pd.testing.assert_frame_equal(got[scores], expected[scores], check_exact=False, rtol=0, atol=1.5e-4)


def bad_files(folder: Path, fixtures_dir: Path) -> dict[str, str]:
    """Broken inputs beside good ones: {file name: the step it must fail at}."""
    data = (fixtures_dir / "london_002_happy.jpg").read_bytes()
    (folder / "b_truncated.jpg").write_bytes(data[: len(data) // 2])
    (folder / "c_empty.png").write_bytes(b"")
    (folder / "d_text.jpg").write_text("not an image\n")
    cv2.imwrite(str(folder / "e_no_face.png"), np.full((240, 320), 128, np.uint8))
    return {"b_truncated.jpg": "read image", "c_empty.png": "read image", "d_text.jpg": "read image",
            "e_no_face.png": "face detection"}


def mixed_folder(tmp_path: Path, fixture_images: list[Path], fixtures_dir: Path) -> tuple[list[str], dict[str, str]]:
    """Good images with bad files in the middle, sorted by name: (paths in folder order, bad ones' steps)."""
    folder = tmp_path / "images"
    folder.mkdir()
    for i, src in enumerate(fixture_images):
        shutil.copy(src, folder / f"{'a' if i < 3 else 'f'}{i}_{src.name}")
    steps = bad_files(folder, fixtures_dir)
    return sorted(str(p) for p in folder.iterdir()), steps


@pytest.fixture(scope="module")
def client():
    """A real LocalCluster on loopback: 2 single-threaded worker processes."""
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as c:
        yield c


def worker_plugins(client) -> dict[str, dict]:
    """Per worker: {plugin name: (id of its Recognizer, images recognised)} of the emrec plugins."""
    def probe(dask_worker):
        return {name: (id(p.recognizer), p.images) for name, p in dask_worker.plugins.items()
                if name.startswith("emrec-recognizer")}
    return client.run(probe)


# --------------------------------------------------------------------------- rows and inputs (no cluster)


def test_timing_stages_match_the_core(recognised):
    _, result = recognised
    assert set(result.timings_ms) == set(TIMING_STAGES), "Recognizer.timings_ms changed: update emrec/batch/rows.py"


def test_a_row_fills_every_column(schema, recognised):
    _, result = recognised
    table = rows_table(result_rows("x.jpg", result), schema)  # raises on a field without a column
    row = table.to_pylist()[0]
    assert [n for n, v in row.items() if v is None] == ["error_step", "error_reason"]
    assert (row["file"], row["face"], row["success"]) == ("x.jpg", 0, True)
    assert [row["face_x"], row["face_y"], row["face_w"], row["face_h"]] == result.face["box"]
    assert row["face_detector"] == result.face["detector"] == "haar"
    assert [row[f"x_{p}"] for p in POINT_IDS] == [result.points[p][0] for p in POINT_IDS]
    assert row["au_code_angles_roi2"] == result.au_codes["angles"]["roi2"]
    assert row["au_code_regional_roi1"] == result.au_codes["regional"]["roi1"]
    assert row["au_probability_regional_roi2"] == result.au_probabilities["roi2"][str(result.au_codes["regional"]["roi2"])]
    assert row["score_regional_roi2_1225"] == result.scores["regional"]["roi2"]["1225"]
    assert row["score_distances_emotion_happy"] == result.scores["distances"]["emotion"]["happy"]
    assert row["wrinkle_roi1"] == result.wrinkles["roi1"]
    assert row["confidence"] == result.confidence and row[f"probability_{result.emotion}"] == result.confidence
    assert sum(row[f"probability_{e}"] for e in EMOTIONS) == pytest.approx(1.0, abs=1e-3)
    assert row["distances_d01"] == result.distances["d01"] and "distances_wrinkle_roi1" not in row
    err = rows_table([error_row("y.jpg", "read image", "file is empty")], schema).to_pylist()[0]
    assert (err["success"], err["error_step"], err["emotion"], err["faces_found"]) == (False, "read image", None, None)


def test_rows_of_several_faces(schema, paste_faces):
    """A row per face, largest first; a face too small for the normalisation is a row with its
    error and box; the image's times once, on face 0."""
    from emrec.acquisition import DetectorOptions

    canvas, _ = paste_faces(3)
    result = Recognizer(detector=DetectorOptions(min_face_fraction=0.05)).recognize(canvas)
    rows = rows_table(result_rows("x.png", result), schema).to_pylist()
    assert [(r["face"], r["success"], r["faces_found"]) for r in rows] == [(0, True, 3), (1, True, 3), (2, False, 3)]
    for r, face in zip(rows, result.faces):
        assert [r["face_x"], r["face_y"], r["face_w"], r["face_h"]] == face.face["box"]
    assert rows[0]["emotion"] == result.emotion and rows[0]["x_8.3"] == result.points["8.3"][0]
    assert rows[1]["emotion"] == result.faces[1].emotion and rows[1]["x_8.3"] == result.faces[1].points["8.3"][0]
    assert rows[1]["score_angles_roi1_125"] == result.faces[1].scores["angles"]["roi1"]["125"]
    small = rows[2]
    assert (small["error_step"], small["emotion"], small["x_8.3"]) == ("normalisation", None, None)
    assert "too small" in small["error_reason"]
    assert rows[0]["time_total_ms"] == result.timings_ms["total"]
    assert rows[1]["time_total_ms"] is None and small["time_total_ms"] is None


def test_collect_inputs(tmp_path, fixture_images, fixtures_dir):
    folder = tmp_path / "set"
    (folder / "sub").mkdir(parents=True)
    for p in fixture_images[:2]:
        shutil.copy(p, folder / p.name)
    shutil.copy(fixture_images[2], folder / "sub" / "unlabelled_name.jpg")
    (folder / "notes.txt").write_text("not an image")
    got = collect_inputs(folder)
    assert got == sorted(str(p) for p in folder.rglob("*.jpg")) and len(got) == 3

    manifest = tmp_path / "manifest.csv"
    manifest.write_text("file,subject,emotion\n"
                        f"{fixture_images[0]},1,neutral\n"
                        f"{fixture_images[1]},1,\n"  # no label: still an image to recognise
                        "missing.jpg,2,happy\n"  # becomes an error row
                        f"{fixture_images[0]},1,neutral\n")  # listed twice: once
    assert collect_inputs(manifest) == sorted([str(fixture_images[0]), str(fixture_images[1]), str(tmp_path / "missing.jpg")])

    listing = tmp_path / "list.txt"
    listing.write_text(f"# frames\n{fixture_images[3]}\n\nset/{fixture_images[0].name}\n{fixture_images[3]}\n")
    assert collect_inputs([listing, fixture_images[4]]) == [str(fixture_images[3]), str(folder / fixture_images[0].name),
                                                            str(fixture_images[4])]
    with pytest.raises(BatchError, match="does not exist"):
        collect_inputs(tmp_path / "nothing")


def test_points_backends():
    assert recognizer_options(None) == {}
    assert recognizer_options("contour") == {"points": "contour"}
    assert recognizer_options(None, 0.1)["detector"].min_face_fraction == 0.1
    with pytest.raises(BatchError, match="points must be one of"):
        RecognizerSpec.create(points="nonsense")
    assert RecognizerSpec.create(points="contour").points == "contour"
    assert RecognizerSpec.create().points == Recognizer().points  # the model's backend


def test_cli_refuses_unknown_points_and_bad_options(tmp_path, fixtures_dir, capsys):
    assert main(["batch", str(fixtures_dir), "--out", str(tmp_path / "r"), "--points", "nonsense"]) == 2
    assert "points" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["batch", str(fixtures_dir), "--out", str(tmp_path / "r"), "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"])
    assert "--workers" in capsys.readouterr().err
    assert main(["batch", str(tmp_path / "nothing"), "--out", str(tmp_path / "r")]) == 2
    assert "input does not exist" in capsys.readouterr().err


# --------------------------------------------------------------------------- the store (no cluster)


def test_store_lock_identity_and_interrupted_merge(tmp_path, recognizer, schema, fixture_images):
    rows = single_process_rows(recognizer, [str(p) for p in fixture_images[:4]])
    meta = {"model": "default", "model_sha256": "abc", "points": None}
    with ResultStore(tmp_path / "r", meta, schema) as store:
        with pytest.raises(BatchError, match="another emrec batch run"):
            ResultStore(tmp_path / "r", meta, schema).__enter__()
        for r in rows:
            store.write_part(rows_table([r], schema))
        parts = store_files(tmp_path / "r")
        saved = {p.name: p.read_bytes() for p in parts}
        merged = store.compact()
    assert [p.name for p in store_files(tmp_path / "r")] == [merged.name]
    # A run killed between writing the merged file and deleting the parts: no row is read twice,
    # and the next run that opens the store deletes the replaced parts.
    for name, data in saved.items():
        (tmp_path / "r" / name).write_bytes(data)
    (tmp_path / "r" / ".tmp-0000-part-x.parquet").write_bytes(b"half a file")
    assert read_store(tmp_path / "r").num_rows == 4
    with ResultStore(tmp_path / "r", meta, schema) as store:
        assert sorted(p.name for p in (tmp_path / "r").iterdir()) == [".lock", META_NAME, merged.name]
        assert set(store.done_files()) == {str(p) for p in fixture_images[:4]}
    with pytest.raises(BatchError, match="another model"):
        ResultStore(tmp_path / "r", dict(meta, model_sha256="other"), schema).__enter__()
    with pytest.raises(BatchError, match="points="):
        ResultStore(tmp_path / "r", dict(meta, points="landmarks"), schema).__enter__()
    with pytest.raises(BatchError, match="min_face=the default"):
        ResultStore(tmp_path / "r", dict(meta, min_face=0.1), schema).__enter__()


# --------------------------------------------------------------------------- on a LocalCluster


def test_recognize_many_equals_single_process(client, recognizer, schema, tmp_path, fixture_images, fixtures_dir,
                                              two_faces_image):
    files, bad = mixed_folder(tmp_path, fixture_images, fixtures_dir)
    missing = str(tmp_path / "images" / "z_missing.jpg")
    files.append(missing)
    files.append(str(two_faces_image))
    df = recognize_many(files, client, chunk_size=3)
    assert list(df["file"].drop_duplicates()) == files  # input order, a row per face
    assert list(df["face"][df["file"] == files[-1]]) == [0, 1]
    assert_equal_to_single_process(df, recognizer, schema, files)
    by_name = df.set_index(df["file"].map(os.path.basename))
    for name, step in bad.items():
        assert not by_name.loc[name, "success"] and by_name.loc[name, "error_step"] == step
    assert by_name.loc["z_missing.jpg", "error_reason"] == "file does not exist"

    # The model loads once per worker, not per task: each worker has one Recognizer, kept
    # when another batch runs on the same cluster.
    before = worker_plugins(client)
    assert len(before) == 2 and all(len(p) == 1 for p in before.values())
    recognize_many(fixtures_dir, client, chunk_size=1)
    after = worker_plugins(client)
    for w, plugins in after.items():
        (name, (rid, images)), = plugins.items()
        assert rid == before[w][name][0] and images >= before[w][name][1]
    assert sum(images for p in after.values() for _, images in p.values()) == len(files) + len(fixture_images)


def test_iter_recognize_yields_chunks(client, fixture_images):
    frames = list(iter_recognize(fixture_images, client, chunk_size=2, max_in_flight=1))
    assert sum(map(len, frames)) == len(fixture_images) and max(map(len, frames)) == 2
    assert pd.concat(frames)["file"].tolist() == [str(p) for p in fixture_images]  # one in flight: in order


def test_points_option_reaches_the_workers(client, tmp_path, fixture_images):
    contour = Recognizer(points="contour")
    files = [str(p) for p in fixture_images[:3]]
    df = recognize_many(files, client, points="contour")
    assert_equal_to_single_process(df, contour, result_schema(contour.model), files)
    run_batch(files, tmp_path / "res", client)  # the default model and its backend
    if RecognizerSpec.create(points="contour").model_sha256 != RecognizerSpec.create().model_sha256:
        with pytest.raises(BatchError, match="holds results made with"):
            run_batch(files, tmp_path / "res", client, points="contour")


def test_min_face_option_reaches_the_workers(client, tmp_path, group_image):
    """The group's small faces are found on the workers as in one process with the same
    detector; a store made with the default smallest face takes no rows made with another."""
    group = str(group_image[0])
    near = Recognizer(detector=DetectorOptions(min_face_fraction=0.1))
    df = recognize_many([group], client, min_face=0.1)
    assert len(df) >= 10 and df["success"].all()
    assert_equal_to_single_process(df, near, result_schema(near.model), [group])
    run_batch([group], tmp_path / "res", client)
    run_batch([group], tmp_path / "res", client, min_face=0.2)  # the default, named: the same rows
    with pytest.raises(BatchError, match="holds results made with min_face=the default"):
        run_batch([group], tmp_path / "res", client, min_face=0.1)
    with pytest.raises(BatchError, match=r"min_face: .*\(0, 1\]"):
        recognize_many([group], client, min_face=0)


def test_both_detectors_option_reaches_the_workers(client, tmp_path):
    """A masked face between two others: found on the workers with both detectors as in one
    process, its row's face_detector "blazeface"; a store made without them takes no such rows."""
    from test_blazeface import masked_group  # noqa: E402  (the tests folder)

    group = tmp_path / "group.png"
    cv2.imwrite(str(group), masked_group())
    both = Recognizer(detector=DetectorOptions(both_detectors=True))
    df = recognize_many([str(group)], client, both_detectors=True)
    assert len(df) == 3 and df["success"].all() and "blazeface" in set(df["face_detector"])
    assert_equal_to_single_process(df, both, result_schema(both.model), [str(group)])
    assert len(recognize_many([str(group)], client)) < 3  # the cascade alone misses the masked face
    run_batch([str(group)], tmp_path / "res", client)
    with pytest.raises(BatchError, match="holds results made with both_detectors off"):
        run_batch([str(group)], tmp_path / "res", client, both_detectors=True)


def test_run_batch_resumes_exports_and_retries(client, recognizer, schema, recognised, tmp_path, fixture_images,
                                               fixtures_dir):
    files, bad = mixed_folder(tmp_path, fixture_images, fixtures_dir)
    n_failing = sum(not r["success"] for r in single_process_rows(recognizer, files))
    folder = tmp_path / "images"
    outs = [tmp_path / "res", tmp_path / "res.csv", tmp_path / "res.parquet"]
    s1 = run_batch(folder, outs, client, chunk_size=2)
    assert (s1.n_inputs, s1.n_recognised, s1.n_skipped, s1.n_errors) == (len(files), len(files), 0, n_failing)
    df = read_results(outs[0])
    assert_equal_to_single_process(df, recognizer, schema, files)
    pd.testing.assert_frame_equal(read_results(outs[2]), df)
    csv = read_results(outs[1])
    assert list(csv.columns) == list(df.columns) and list(csv["file"]) == list(df["file"])
    assert list(csv["emotion"].fillna("")) == list(df["emotion"].fillna(""))
    assert np.allclose(csv["x_8.3"].astype(float), df["x_8.3"].astype(float), equal_nan=True)
    assert len(store_files(outs[0])) == 1  # the run's parts were merged

    # Nothing to do the second time; a new image alone the third.
    s2 = run_batch(folder, outs, client)
    assert (s2.n_recognised, s2.n_skipped) == (0, len(files))
    shutil.copy(fixture_images[0], folder / "g_new.jpg")
    s3 = run_batch(folder, outs, client)
    assert (s3.n_recognised, s3.n_skipped) == (1, len(files))

    # retry_errors: the truncated file, now repaired, gets a result; the other errors stay, once.
    n_failing = sum(not r["success"] for r in single_process_rows(recognizer, sorted(map(str, folder.iterdir()))))
    shutil.copy(recognised[0], folder / "b_truncated.jpg")
    s4 = run_batch(folder, outs, client, retry_errors=True)
    assert (s4.n_recognised, s4.n_errors) == (n_failing, n_failing - 1)
    df = read_results(outs[2])
    assert df["file"].is_unique and len(df) == len(files) + 1
    assert df.set_index("file").loc[str(folder / "b_truncated.jpg"), "success"]
    assert_equal_to_single_process(read_results(outs[0]), recognizer, schema, sorted(map(str, folder.iterdir())))


def test_a_worker_crash_is_an_error_row(fixture_images, recognizer, schema):
    """A file that kills its worker process (a crash in native code) is an error row; the
    batch goes on and the other images of its chunk get their results."""
    def crashing_task(files, plugin_name):
        if any("crash" in f for f in files):
            if len(files) == 1:
                os._exit(1)  # dies like a segfault would
            os.kill(os.getpid(), signal.SIGKILL)
        return recognize_chunk(files, plugin_name)

    files = [str(p) for p in fixture_images[:3]] + ["/nonexistent/crash.jpg"] + [str(fixture_images[3])]
    spec = RecognizerSpec.create()
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                         scheduler_kwargs={"dashboard": False}, silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as c:
        prepare_workers(c, spec)
        rows = [r for _, chunk_rows in iter_chunk_rows(c, files, spec, chunk_size=5, task=crashing_task) for r in chunk_rows]
    by_file = {r["file"]: r for r in rows}
    assert sorted(by_file) == sorted(files) and len(rows) == len(files)
    assert by_file["/nonexistent/crash.jpg"]["error_step"] == STEP_WORKER
    others = [f for f in files if "crash" not in f]
    assert_equal_to_single_process(to_pandas(rows_table([by_file[f] for f in others], schema)), recognizer, schema, others)


def test_taiwanese_subset_equals_single_process(client, recognizer, schema, taiwanese, tmp_path):
    """Real dataset images (read in place): a text file of 48 paths, relative to it."""
    listing = tmp_path / "taiwanese.txt"
    names = sorted(os.listdir(taiwanese / "images"))[::25][:48]
    listing.write_text("\n".join(os.path.relpath(taiwanese / "images" / n, tmp_path) for n in names) + "\n")
    df = recognize_many(listing, client)
    assert len(df) == len(names)
    assert_equal_to_single_process(df, recognizer, schema, [str(taiwanese / "images" / n) for n in names])


# --------------------------------------------------------------------------- the command, in processes


def _emrec(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "emrec.cli", "batch", *map(str, args)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def _group_alive(pgid: int) -> list[int]:
    """PIDs of live (not zombie) processes in a process group."""
    alive = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                alive.append(int(d.name))
    return alive


def _start_until_parts(folder: Path, res: Path, n_parts: int) -> subprocess.Popen:
    """`emrec batch` (1 worker, 2 images per task) in a process group of its own, once `res`
    holds n_parts part files."""
    proc = _emrec(folder, "--out", res, "--workers", "1", "--chunk-size", "2", "-q", start_new_session=True)
    deadline = time.monotonic() + TIMEOUT
    while len(list(res.glob("part-*.parquet"))) < n_parts:
        if proc.poll() is not None or time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"batch ended or stalled before it was stopped: {proc.communicate()}")
        time.sleep(0.02)
    return proc


def _assert_group_gone(pgid: int) -> None:
    deadline = time.monotonic() + 30
    while _group_alive(pgid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _group_alive(pgid), "processes of the stopped batch are still running"


def test_killed_run_resumes_without_loss_or_duplicates(tmp_path, recognizer, schema, fixture_images):
    """SIGKILL the whole `emrec batch` process group (driver, scheduler, workers) mid-run, then
    SIGTERM the next run's driver alone (it must stop its cluster itself); the third run does
    the rest: every input exactly once, no duplicated row, results as single-process."""
    folder = tmp_path / "frames"
    folder.mkdir()
    target = {}
    for i in range(80):
        link = folder / f"frame_{i:04d}.jpg"
        link.symlink_to(fixture_images[i % len(fixture_images)])
        target[str(link)] = str(fixture_images[i % len(fixture_images)])
    res = tmp_path / "res"

    proc = _start_until_parts(folder, res, 3)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    _assert_group_gone(proc.pid)
    done_killed = read_store(res).num_rows
    assert 0 < done_killed < len(target), "the run was not interrupted"

    parts = len(list(res.glob("part-*.parquet")))
    proc = _start_until_parts(folder, res, parts + 3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130 and "run the same command again to resume" in err, err
    _assert_group_gone(proc.pid)
    done_stopped = read_store(res).num_rows
    assert done_killed < done_stopped < len(target), "the second run was not interrupted"
    assert not list(res.glob("data-*.parquet"))  # no merge in an interrupted run

    proc = _emrec(folder, "--out", res, "--out", tmp_path / "res.csv", "--workers", "2", "-q")
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 0, err
    assert f"{len(target) - done_stopped} recognised" in err and f"{done_stopped} already done" in err
    df = read_results(res)
    assert sorted(df["file"]) == sorted(target)
    assert not df.duplicated(subset=["file", "face"]).any()
    assert_equal_to_single_process(df, recognizer, schema, sorted(target), target.get)
    assert sorted(read_results(tmp_path / "res.csv")["file"]) == sorted(target)
    assert not list(res.glob(".tmp-*"))


@pytest.fixture()
def dask_cluster_processes(tmp_path):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, stopped by PID afterwards."""
    procs: list[subprocess.Popen] = []
    logs = tmp_path / "dask-logs"
    logs.mkdir()

    def start(name, *args):
        log = open(logs / f"{name}.log", "w")
        procs.append(subprocess.Popen([str(BIN / "dask"), *args], stdout=log, stderr=subprocess.STDOUT,
                                      cwd=tmp_path, start_new_session=True))
        return procs[-1]

    sched_file = tmp_path / "scheduler.json"
    try:
        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--dashboard-address", "127.0.0.1:0", "--scheduler-file", sched_file)
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert procs[0].poll() is None, (logs / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in (1, 2):
            start(f"worker{i}", "worker", address, "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1",
                  "--no-dashboard", "--name", f"w{i}")
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
        yield address, sched_file
    finally:
        for p in reversed(procs):  # workers first, then the scheduler
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)  # the group of the process we started
                p.wait()


def test_cli_with_an_explicit_scheduler(dask_cluster_processes, tmp_path, recognizer, schema, fixture_images, fixtures_dir):
    address, sched_file = dask_cluster_processes
    res = tmp_path / "res.parquet"
    assert main(["batch", str(fixtures_dir), "--out", str(res), "--scheduler", address, "--chunk-size", "1", "-q"]) == 0
    df = read_results(res)
    assert_equal_to_single_process(df, recognizer, schema, [str(p) for p in fixture_images])
    with Client(address) as c:
        plugins = worker_plugins(c)
    assert len(plugins) == 2 and all(len(p) == 1 for p in plugins.values())  # the model on both machines
    # The scheduler file works as the address too; everything is done already.
    assert main(["batch", str(fixtures_dir), "--out", str(res), "--scheduler", str(sched_file), "-q"]) == 0
    assert len(read_results(res)) == len(fixture_images)
