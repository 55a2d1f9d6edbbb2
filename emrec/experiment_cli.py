"""`emrec experiment DATA --out REPORT_DIR [--seeds N]`: chapter 6 as a report (emrec.experiment)."""

from __future__ import annotations

import shlex
import sys
import time


def register(subparsers) -> None:
    x = subparsers.add_parser("experiment", help="the experiments of chapter 6 as a report (partitions, ablations, leave one person out)")
    x.add_argument("data", help="labelled set with the person of every image (manifest subject column or RaFD names)")
    x.add_argument("--out", required=True, help="report folder: report.md, report.html, metrics.json, PNG plots")
    x.add_argument("--seeds", type=int, default=10, help="random person splits per partition (default 10)")
    x.add_argument("--partitions", default="0.40,0.45,0.50,0.55,0.60", help="training shares (default: Table 6.2)")
    x.add_argument("--folds", type=int, default=5, help="person-grouped folds of the C/gamma grid search (default 5)")
    x.add_argument("--search", choices=("per-partition", "per-split"), default="per-partition",
                   help="grid search on the first seed of each partition (default) or on every split")
    x.add_argument("--no-lopo", action="store_true", help="skip leave-one-person-out")
    x.add_argument("--no-ablations", action="store_true", help="skip the ablations of 6.2.4")
    x.add_argument("--jobs", type=int, default=2, help="parallel grid-search jobs (default 2)")
    x.add_argument("--points", choices=("contour", "landmarks"), default="contour",
                   help="feature points: the thesis's contours (default) or dlib's landmarks")
    x.add_argument("--align", action="store_true", help="level tilted faces' eyes first (section 7.3)")
    x.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    x.set_defaults(func=cmd_experiment)


def cmd_experiment(args) -> int:
    from .experiment import Experiment, ExperimentConfig
    from .report import write_report

    progress = None
    if not args.quiet:
        from tqdm import tqdm

        progress = lambda items, desc: tqdm(items, desc=desc, file=sys.stderr, leave=False)  # noqa: E731
    config = ExperimentConfig(
        seeds=args.seeds, partitions=tuple(float(p) for p in args.partitions.split(",")), folds=args.folds,
        search=args.search, leave_one_person_out=not args.no_lopo, ablations=not args.no_ablations, n_jobs=args.jobs,
        points=args.points, align=args.align,
    )
    t = time.perf_counter()
    metrics = Experiment(args.data, config, progress).run()
    metrics["command"] = "emrec " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["experiment"] else "emrec experiment"
    paths = write_report(metrics, args.out)
    for p in metrics["partitions"]:
        a = p["accuracy"]
        print(f"partition {p['label']}: distances {100 * a['distances']['mean']:.2f}% ± {100 * a['distances']['std']:.2f}, "
              f"angles {100 * a['angles']['mean']:.2f}% ± {100 * a['angles']['std']:.2f}")
    if "leave_one_person_out" in metrics:
        lo = metrics["leave_one_person_out"]["accuracy"]
        print(f"leave one person out: distances {100 * lo['distances']:.2f}%, angles {100 * lo['angles']:.2f}%")
    print(f"report: {paths['markdown']} ({paths['html'].name}, {paths['metrics'].name}); took {time.perf_counter() - t:.0f} s")
    return 0
