"""How long the `emrec` command takes to start, before any image: each measured in a new process.

    .venv/bin/python benchmarks/bench_startup.py [--repeats 5] [--json out.json]

scikit-learn and skops (which imports every scikit-learn estimator to know which types it may
load), and through them SciPy and pandas, take 3-4 s to import on a slow machine. The command
line imports nothing of them to parse (emrec/cli.py; `import emrec` names its classes lazily,
emrec/__init__.py), and recognising reads the model file's decision functions and shape-free
warp as arrays (emrec.decision, format version 2): only training, and a version 1 model file,
import them.

Measured, median of --repeats runs each (seconds, and the ratio to the baseline), and the largest
peak resident memory of the runs (MB):
  - `emrec --version`, `emrec --help`, `emrec recognize --help`;
  - `emrec recognize --min-face 2 x.jpg` (an argument error);
  - `import emrec`, `import emrec.facs` and `import emrec.recognizer`;
  - `emrec recognize` of the shipped sample: the first answer, with the model, dlib's 68-point
    model (~0.5-0.7 s) and the warm-up;
  - the baseline: the same with the shipped model written as a version 1 file (its SVMs in skops
    format alone, as every model was before the twenty-sixth session; a temporary file).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from emrec.atomic import write_text_atomically

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("sklearn", "skops", "scipy", "pandas", "dlib", "emrec.recognizer")
COMMAND = [sys.executable, "-m", "emrec.cli"]
PYTHON = [sys.executable, "-c"]
BASELINE = "emrec recognize, version 1 model (the baseline)"


def version_1_copy(folder: Path) -> Path:
    """The shipped model file as format version 1 wrote it (the estimators alone: no decision
    functions' arrays, no shape-free warp), written by a child process: this one imports no
    recogniser, since a child's peak memory counts the parent's pages until the child's exec."""
    out = folder / "model_version_1.json"
    code = ("import sys; from emrec.model import EmrecModel; from emrec.recognizer import default_model_path; "
            "EmrecModel.load(default_model_path()).save(sys.argv[1], format_version=1)")
    subprocess.run([*PYTHON, code, str(out)], cwd=REPO, check=True, timeout=300)
    return out


def runs(old_model: Path) -> dict[str, tuple[list[str], int]]:
    """{what: (argv, the exit status it must give)}."""
    return {
        "emrec --version": ([*COMMAND, "--version"], 0),
        "emrec --help": ([*COMMAND, "--help"], 0),
        "emrec recognize --help": ([*COMMAND, "recognize", "--help"], 0),
        "emrec recognize --min-face 2 x.jpg": ([*COMMAND, "recognize", "--min-face", "2", "x.jpg"], 2),
        "import emrec": ([*PYTHON, "import emrec"], 0),
        "import emrec.facs": ([*PYTHON, "import emrec.facs"], 0),
        "import emrec.recognizer": ([*PYTHON, "import emrec.recognizer"], 0),
        "emrec recognize (the sample)": ([*COMMAND, "recognize"], 0),
        BASELINE: ([*COMMAND, "recognize", "--model", str(old_model)], 0),
    }


def seconds_and_peak(argv: list[str], status: int) -> tuple[float, float]:
    """The command's wall time (s) and its process's peak resident memory (MB, os.wait4's rusage)."""
    with tempfile.TemporaryFile() as err:
        t = time.perf_counter()
        child = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=err)
        try:
            _, code, usage = os.wait4(child.pid, 0)
        except BaseException:
            child.kill()
            raise
        took = time.perf_counter() - t
        child.returncode = os.waitstatus_to_exitcode(code)
        if child.returncode != status:
            err.seek(0)
            raise SystemExit(f"{' '.join(argv[1:])}: exit status {child.returncode}, expected {status}\n"
                             f"{err.read().decode(errors='replace')}")
    return took, usage.ru_maxrss / 1024  # Linux: kilobytes


def heavy_imports(code: str) -> list[str]:
    """The heavy modules that running `code` in a new process imports."""
    code += f"; import sys; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    return subprocess.run([*PYTHON, code], cwd=REPO, capture_output=True, text=True, timeout=300, check=True).stdout.split()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="runs of each, in new processes, taking turns")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be 1 or more")
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    folder = tempfile.TemporaryDirectory(prefix="emrec-startup-")
    todo = runs(version_1_copy(Path(folder.name)))
    times: dict[str, list[float]] = {what: [] for what in todo}
    peaks: dict[str, list[float]] = {what: [] for what in todo}
    for _ in range(args.repeats):
        for what, (argv, status) in todo.items():
            took, peak = seconds_and_peak(argv, status)
            times[what].append(took)
            peaks[what].append(peak)
    median = {what: statistics.median(t) for what, t in times.items()}
    peak_mb = {what: max(p) for what, p in peaks.items()}
    base = median[BASELINE]
    print(f"\n== start-up, new process, median of {args.repeats} (s; ratio to the baseline; peak resident memory, MB) ==")
    for what, s in median.items():
        print(f"  {what:50s}{s:8.2f}{s / base:8.2f}{peak_mb[what]:8.0f}")
    heavy = heavy_imports("import emrec.cli; emrec.cli.build_parser()")
    recognising = heavy_imports("from emrec import Recognizer; from emrec.recognizer import sample_image_path; "
                                "Recognizer().recognize(sample_image_path())")
    folder.cleanup()
    print(f"modules the parser imports of {', '.join(HEAVY)}: {', '.join(heavy) or 'none'}")
    print(f"modules recognising the sample imports of them: {', '.join(recognising) or 'none'}")
    if args.json:
        write_text_atomically(args.json, json.dumps({"median_s": median, "ratio": {w: s / base for w, s in median.items()}, "peak_mb": peak_mb,
                                                     "parser_imports": heavy, "recognition_imports": recognising}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
