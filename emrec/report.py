"""The experiment report: metrics.json, PNG plots, report.md and report.html (images embedded).

Both documents are written from one list of blocks (headings, captions, tables, images), so the
numbers of report.md and report.html are the same strings, formatted from metrics.json.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from .atomic import write_text_atomically
from .evaluation import metrics_from_matrix, plot_confusion_matrix, plot_roc, pyplot, save_figure
from .facs import EMOTIONS

KINDS = ("distances", "angles")


def pct(x: float | None) -> str:
    """Accuracy as report.md prints it: 62.09%."""
    return "n/a" if x is None else f"{100 * x:.2f}%"


def pm(d: dict) -> str:
    """mean +- std as a percentage."""
    return f"{pct(d['mean'])} ± {100 * d['std']:.2f}"


# --- plots -----------------------------------------------------------------------------------


def _save(fig, path: Path) -> None:
    save_figure(fig, path, dpi=110)
    pyplot().close(fig)


def plot_accuracy(metrics: dict, path: Path) -> None:
    """Figure 6.13: accuracy over the partitions, both parameter types, error bars, human line."""
    plt = pyplot()
    parts = metrics["partitions"]
    x = np.arange(len(parts))
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for kind, marker in zip(KINDS, ("o", "s")):
        m = [100 * p["accuracy"][kind]["mean"] for p in parts]
        s = [100 * p["accuracy"][kind]["std"] for p in parts]
        ax.errorbar(x, m, yerr=s, marker=marker, capsize=4, label=f"{kind} (emrec)")
    thesis = metrics["thesis"]
    for kind, marker in zip(KINDS, ("x", "+")):
        pts = [(i, 100 * thesis[kind][str(p["train_fraction"])]) for i, p in enumerate(parts)
               if str(p["train_fraction"]) in thesis[kind]]
        if pts:
            ax.plot(*zip(*pts), linestyle="none", marker=marker, markersize=9, color="grey", label=f"{kind} (thesis, RaFD)")
    humans = [p["human_agreement"] for p in parts if p["human_agreement"] is not None]
    if humans:
        ax.axhline(100 * float(np.mean(humans)), color="green", linestyle="--", label="human raters (non-neutral)")
    majority = 100 * max(metrics["dataset"]["per_emotion"].values()) / metrics["dataset"]["n_images"]
    ax.axhline(majority, color="red", linestyle=":", label="majority class")
    ax.set_xticks(x, [p["label"] for p in parts])
    ax.set_xlabel("partition: training / testing (% of images, by person)")
    ax.set_ylabel("accuracy (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("Accuracy over the partitions of Table 6.2")
    _save(fig, path)


def plot_precision(pooled: dict, path: Path, title: str) -> None:
    """Figure 6.15: precision per emotion, both parameter types."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    x = np.arange(len(EMOTIONS))
    for i, kind in enumerate(KINDS):
        vals = [pooled[kind]["per_class"][e]["precision"] for e in EMOTIONS]
        ax.bar(x + (i - 0.5) * 0.38, vals, width=0.38, label=kind)
    ax.set_xticks(x, EMOTIONS, rotation=20)
    ax.set_ylim(0, 1)
    ax.set_ylabel("precision")
    ax.set_title(title)
    ax.legend(fontsize=8)
    _save(fig, path)


# --- documents -------------------------------------------------------------------------------


def _table(header: list[str], rows: list[list[str]]) -> tuple:
    return ("table", header, rows)


def _matrix_table(matrix: list[list[int]]) -> tuple:
    failed = any(row[-1] for row in matrix) if len(matrix[0]) > len(EMOTIONS) else False
    header = ["true \\ recognised", *EMOTIONS] + (["failed"] if failed else [])
    rows = [[e, *[str(v) for v in row[: len(EMOTIONS)]]] + ([str(row[-1])] if failed else []) for e, row in zip(EMOTIONS, matrix)]
    return _table(header, rows)


def _class_table(pooled: dict) -> tuple:
    rows = []
    for e in EMOTIONS:
        row = [e]
        for kind in KINDS:
            c = pooled[kind]["per_class"][e]
            row += [f"{c['precision']:.3f}", f"{c['recall']:.3f}", f"{c['specificity']:.3f}", f"{c['false_positive_rate']:.3f}"]
        rows.append(row)
    return _table(["emotion", *[f"{k[0]}: {m}" for k in KINDS for m in ("precision", "recall", "specificity", "FPR")]], rows)


def build_blocks(metrics: dict, out: Path) -> list[tuple]:
    """The report's content, as blocks; writes the plots into `out` on the way."""
    b: list[tuple] = []
    ds, cfg = metrics["dataset"], metrics["config"]
    feats = metrics["features"]
    b.append(("h1", "emrec experiments (chapter 6 of the thesis)"))
    b.append(("p", f"Dataset `{ds['root']}` ({ds['source']}): {ds['n_images']} images of {ds['n_persons']} persons; "
                   f"per emotion: " + ", ".join(f"{e} {n}" for e, n in ds["per_emotion"].items()) + "."))
    b.append(("p", f"Feature points: {cfg.get('points', 'contour')}" + (" (faces aligned by the eyes)" if cfg.get("align") else "")
                   + (" — the thesis's method." if cfg.get("points", "contour") == "contour" else ", beside the thesis's contour method.")))
    b.append(("p", f"Every partition is person-independent (no person in training and testing) and balanced by "
                   f"emotion, over {cfg['seeds']} seeded random splits; C and gamma by person-grouped "
                   f"{cfg['folds']}-fold grid search ({cfg['search']}). The thesis's figures come from RaFD "
                   f"(57 adults, 399 images): the datasets differ, so the comparison shows scale, not a ranking."))
    if "command" in metrics:
        b.append(("code", metrics["command"]))
    b.append(("p", f"Feature extraction: {feats['seconds_per_image'] * 1000:.1f} ms per image; it failed on "
                   f"{feats['failed']} of {ds['n_images']} images"
                   + (" (" + ", ".join(f"{n} at {s}" for s, n in feats["failed_by_step"].items()) + ")" if feats["failed"] else "")
                   + ". Failed images are scored as errors (the 'failed' column), never dropped."))
    if ds["unlabelled"]:
        b.append(("p", f"{len(ds['unlabelled'])} files could not be labelled and were not used."))

    # Accuracy over partitions (Table 6.2, Figure 6.13).
    b.append(("h2", "Accuracy per partition (Table 6.2, Figure 6.13)"))
    rows = []
    for p in metrics["partitions"]:
        th = metrics["thesis"]
        rows.append([p["label"], f"{p['n_train_mean']:.0f} / {p['n_test_mean']:.0f}", pm(p["accuracy"]["distances"]), pm(p["accuracy"]["angles"]),
                     pct(p["roi_accuracy"]["distances"]["roi1"]["mean"]), pct(p["roi_accuracy"]["distances"]["roi2"]["mean"]),
                     pct(p["human_agreement"]), pct(th["distances"].get(str(p["train_fraction"]))), pct(th["angles"].get(str(p["train_fraction"])))])
    b.append(("caption", "Accuracy (equation 6.10) as mean ± standard deviation over the seeds, with the AU accuracy of "
                         "the ROI SVMs (distances) and, where known, the human raters and the thesis."))
    b.append(_table(["train/test", "images train / test", "distances", "angles", "ROI1 AUs (d)", "ROI2 AUs (d)",
                     "human raters", "thesis (d)", "thesis (a)"], rows))
    plot_accuracy(metrics, out / "accuracy_partitions.png")
    b.append(("img", "accuracy_partitions.png", "Accuracy of distance and angle parameters over the partitions, with "
                     "standard deviations, the thesis's values, the human raters and the majority class."))

    # Per partition: confusion matrices, per-class metrics, ROC, precision.
    for p in metrics["partitions"]:
        tag = p["label"].replace("/", "_")
        b.append(("h2", f"Partition {p['label']}"))
        pooled = p["pooled"]
        for kind in KINDS:
            ev = metrics_from_matrix(np.array(pooled[kind]["matrix"]))
            name = f"confusion_{kind}_{tag}.png"
            plot_confusion_matrix(ev, out / name, title=f"{kind}, {p['label']}, all seeds")
            b.append(("caption", f"Confusion matrix by {kind}, summed over the {len(p['runs'])} seeds "
                                 f"(accuracy {pct(pooled[kind]['accuracy'])}; Figures 6.6, 6.7, D.11-D.20)."))
            b.append(_matrix_table(pooled[kind]["matrix"]))
            b.append(("img", name, f"Confusion matrix by {kind} parameters, partition {p['label']}, as a heat map."))
        b.append(("caption", "Per-class precision, recall, specificity and false-positive rate (equations 6.1-6.4) of the summed matrices."))
        b.append(_class_table(pooled))
        evs = {kind: metrics_from_matrix(np.array(pooled[kind]["matrix"])) for kind in KINDS}
        plot_roc(evs, out / f"roc_{tag}.png", title=f"ROC points, partition {p['label']}")
        b.append(("img", f"roc_{tag}.png", "ROC graph (Figures 6.8-6.12): one point per emotion, false-positive rate against "
                                            "true-positive rate; the diagonal is random guessing."))
        plot_precision(pooled, out / f"precision_{tag}.png", f"Precision per emotion, partition {p['label']}")
        b.append(("img", f"precision_{tag}.png", "Precision per emotion (Figure 6.15) by distance and angle parameters."))
        b.append(("caption", f"C and gamma chosen for the five SVMs (Tables 6.3-6.5); training "
                             f"{p['train_seconds_mean']:.2f} s per run ({1000 * p['train_seconds_mean'] / p['n_train_mean']:.2f} ms per image, "
                             f"SVMs only), testing {p['test_seconds_mean']:.3f} s per run ({1000 * p['test_seconds_mean'] / p['n_test_mean']:.2f} ms per image, "
                             f"classification only); add {feats['seconds_per_image'] * 1000:.1f} ms per image of feature extraction."))
        b.append(_table(["SVM", "C", "gamma", "selection"],
                        [[n, f"{v['C']:g}", f"{v['gamma']:g}", v["selection"]] for n, v in p["svm_parameters"].items()]))

    all_evs = {f"{kind} {p['label']}": metrics_from_matrix(np.array(p["pooled"][kind]["matrix"]))
               for kind in KINDS for p in metrics["partitions"]}
    plot_roc(all_evs, out / "roc_all.png", title="ROC points, all partitions")
    b.append(("h2", "ROC over all partitions (Figures 6.10-6.12)"))
    b.append(("img", "roc_all.png", "ROC points of every emotion for distance and angle parameters over all partitions."))

    if "ablations" in metrics:
        a = metrics["ablations"]
        b.append(("h2", "Ablations of section 6.2.4"))
        b.append(("caption", f"At partition {round(100 * a['train_fraction'])}/{round(100 * (1 - a['train_fraction']))}, "
                             f"mean ± std over the seeds; the thesis: scaling 60.87% vs 57.76% (distances, partition 5), "
                             f"sides separate 60.21% vs averaged 56.72% (mean over partitions), extra combinations +3% (distances)."))
        rows = [[v, pm(r["accuracy"]["distances"]), pm(r["accuracy"]["angles"]),
                 pct(r["roi_accuracy"]["distances"]["roi1"]["mean"]), pct(r["roi_accuracy"]["distances"]["roi2"]["mean"]),
                 pct(r["roi_accuracy"]["angles"]["roi1"]["mean"]), pct(r["roi_accuracy"]["angles"]["roi2"]["mean"])]
                for v, r in a["variants"].items()]
        b.append(_table(["variant", "distances", "angles", "ROI1 only (d)", "ROI2 only (d)", "ROI1 only (a)", "ROI2 only (a)"], rows))

    if "leave_one_person_out" in metrics:
        lo = metrics["leave_one_person_out"]
        b.append(("h2", "Leave one person out"))
        b.append(("caption", f"Each of the {lo['n_persons']} persons tested once by SVMs trained on all the others "
                             f"({lo['parameters']}): accuracy by distances {pct(lo['accuracy']['distances'])}, "
                             f"by angles {pct(lo['accuracy']['angles'])}."))
        for kind in KINDS:
            b.append(("caption", f"Confusion matrix by {kind}, all persons."))
            b.append(_matrix_table(lo["pooled"][kind]["matrix"]))
            ev = metrics_from_matrix(np.array(lo["pooled"][kind]["matrix"]))
            plot_confusion_matrix(ev, out / f"confusion_{kind}_lopo.png", title=f"{kind}, leave one person out")
            b.append(("img", f"confusion_{kind}_lopo.png", f"Leave-one-person-out confusion matrix by {kind}, as a heat map."))

    # Comparison with the thesis.
    b.append(("h2", "Comparison with the thesis"))
    th = metrics["thesis"]
    parts = {str(p["train_fraction"]): p for p in metrics["partitions"]}
    rows = []
    for kind in KINDS:
        for f, v in th[kind].items():
            if f in parts:
                rows.append([f"{kind}, partition {parts[f]['label']}", pct(v), pm(parts[f]["accuracy"][kind])])
    best = max((p["accuracy"]["distances"]["mean"] for p in metrics["partitions"]), default=None)
    rows.append(["best mean accuracy by distances", pct(th["best"]), pct(best)])
    if "leave_one_person_out" in metrics:
        rows.append(["leave one person out (distances)", "not run", pct(metrics["leave_one_person_out"]["accuracy"]["distances"])])
    b.append(("caption", "The thesis's accuracies (RaFD) beside emrec's on this dataset; the datasets differ."))
    b.append(_table(["figure", "thesis", "emrec"], rows))
    if "0.55" in parts:
        b.append(("caption", "The thesis's confusion matrix of Figure 6.16 (distances, 55/45, RaFD) for comparison with the 55/45 matrices above."))
        b.append(_matrix_table(th["confusion_partition_4"]))
    b.append(("p", f"Total time of this experiment: {metrics['seconds']:.0f} s."))
    return b


def _md(blocks: list[tuple]) -> str:
    out = []
    for blk in blocks:
        kind = blk[0]
        if kind == "h1":
            out.append(f"# {blk[1]}\n")
        elif kind == "h2":
            out.append(f"## {blk[1]}\n")
        elif kind in ("p", "caption"):
            out.append(("*" + blk[1] + "*" if kind == "caption" else blk[1]) + "\n")
        elif kind == "code":
            out.append(f"```\n{blk[1]}\n```\n")
        elif kind == "table":
            header, rows = blk[1], blk[2]
            out.append("| " + " | ".join(header) + " |\n|" + "---|" * len(header) + "\n"
                       + "".join("| " + " | ".join(r) + " |\n" for r in rows))
        elif kind == "img":
            out.append(f"![{blk[2]}]({blk[1]})\n\n*{blk[2]}*\n")
    return "\n".join(out)


def _inline_md(text: str) -> str:
    """`code` spans of a paragraph as HTML (the only markdown the blocks use)."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def _html(blocks: list[tuple], out: Path) -> str:
    body = []
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{html.escape(blk[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_md(blk[1])}</p>")
        elif kind == "caption":
            body.append(f"<p class='caption'>{_inline_md(blk[1])}</p>")
        elif kind == "code":
            body.append(f"<pre>{html.escape(blk[1])}</pre>")
        elif kind == "table":
            head = "".join(f"<th>{html.escape(h)}</th>" for h in blk[1])
            rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in blk[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img":
            data = base64.b64encode((out / blk[1]).read_bytes()).decode("ascii")
            body.append(f"<figure><img alt='{html.escape(blk[2])}' src='data:image/png;base64,{data}'>"
                        f"<figcaption>{html.escape(blk[2])}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:.5em 0 1.5em}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}"
             "td:first-child,th:first-child{text-align:left}.caption,figcaption{font-style:italic;color:#333}"
             "img{max-width:100%}pre{background:#f4f4f4;padding:.5em}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>emrec experiments</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def write_report(metrics: dict, out_dir: str | Path) -> dict[str, Path]:
    """Write metrics.json, the plots, report.md and report.html into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    blocks = build_blocks(metrics, out)
    paths = {"metrics": out / "metrics.json", "markdown": out / "report.md", "html": out / "report.html"}
    write_text_atomically(paths["metrics"], json.dumps(metrics, indent=1, sort_keys=True))
    write_text_atomically(paths["markdown"], _md(blocks))
    write_text_atomically(paths["html"], _html(blocks, out))
    return paths
