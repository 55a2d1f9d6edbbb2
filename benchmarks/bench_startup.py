"""How long the `emrec` command takes to start, before any image: each measured in a new process.

    .venv/bin/python benchmarks/bench_startup.py [--repeats 5] [--json out.json]

The recogniser imports scikit-learn and skops (which imports every scikit-learn estimator to
know which types it may load), and through them SciPy and pandas: 3-4 s on a slow machine. The
command line imports them only in the commands that recognise (emrec/cli.py; `import emrec`
names its classes lazily, emrec/__init__.py), so its help, its version and its argument errors
answer without them.

Measured, median of --repeats runs each (seconds, and the ratio to the baseline: what every
command started with before, the recogniser's module imported):
  - `emrec --version`, `emrec --help`, `emrec recognize --help`;
  - `emrec recognize --min-face 2 x.jpg` (an argument error);
  - `import emrec` and `import emrec.facs`;
  - the baseline, `import emrec.recognizer`;
  - `emrec recognize` of the shipped sample: the first answer, with the model, dlib's 68-point
    model (~0.7 s) and the warm-up.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from emrec.atomic import write_text_atomically

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("sklearn", "skops", "scipy", "pandas", "dlib", "emrec.recognizer")
COMMAND = [sys.executable, "-m", "emrec.cli"]
PYTHON = [sys.executable, "-c"]
BASELINE = "import emrec.recognizer (the baseline)"


def runs() -> dict[str, tuple[list[str], int]]:
    """{what: (argv, the exit status it must give)}."""
    return {
        "emrec --version": ([*COMMAND, "--version"], 0),
        "emrec --help": ([*COMMAND, "--help"], 0),
        "emrec recognize --help": ([*COMMAND, "recognize", "--help"], 0),
        "emrec recognize --min-face 2 x.jpg": ([*COMMAND, "recognize", "--min-face", "2", "x.jpg"], 2),
        "import emrec": ([*PYTHON, "import emrec"], 0),
        "import emrec.facs": ([*PYTHON, "import emrec.facs"], 0),
        BASELINE: ([*PYTHON, "import emrec.recognizer"], 0),
        "emrec recognize (the sample)": ([*COMMAND, "recognize"], 0),
    }


def seconds(argv: list[str], status: int) -> float:
    t = time.perf_counter()
    done = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=300)
    took = time.perf_counter() - t
    if done.returncode != status:
        raise SystemExit(f"{' '.join(argv[1:])}: exit status {done.returncode}, expected {status}\n{done.stderr}")
    return took


def loaded_by_the_parser() -> list[str]:
    """The heavy modules that building the command line's parser imports (none, by design)."""
    code = ("import sys, emrec.cli; emrec.cli.build_parser(); "
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    return subprocess.run([*PYTHON, code], cwd=REPO, capture_output=True, text=True, timeout=300, check=True).stdout.split()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="runs of each, in new processes, taking turns")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be 1 or more")
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    todo = runs()
    times: dict[str, list[float]] = {what: [] for what in todo}
    for _ in range(args.repeats):
        for what, (argv, status) in todo.items():
            times[what].append(seconds(argv, status))
    median = {what: statistics.median(t) for what, t in times.items()}
    base = median[BASELINE]
    print(f"\n== start-up, new process, median of {args.repeats} (s; ratio to the baseline) ==")
    for what, s in median.items():
        print(f"  {what:42s}{s:8.2f}{s / base:8.2f}")
    heavy = loaded_by_the_parser()
    print(f"modules the parser imports of {', '.join(HEAVY)}: {', '.join(heavy) or 'none'}")
    if args.json:
        write_text_atomically(args.json, json.dumps({"median_s": median, "ratio": {w: s / base for w, s in median.items()},
                                                     "parser_imports": heavy}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
