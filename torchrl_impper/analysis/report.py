"""``impper-report``: a sweep's (or any run folders') results as a table, and as curves.

Finds every run folder under the given paths (a folder with ``config_resolved.yaml``: a Hydra
multirun, ``runs/``, single runs), groups them by task (``--task``, default ``env.name``) and
scheme (``--group``, default ``replay.name``), and prints per task and scheme, over the group's
runs cut to the frames they all logged (``--metric``, default ``eval/return``):

* ``final``: the value at the last shared frame;
* ``best``: the highest value over the shared frames;
* ``auc``: the area under the curve over its frame span (its trapezoidal mean,
  :func:`~torchrl_impper.analysis.curves.normalized_auc`);

each as the interquartile mean over runs with its 95% stratified-bootstrap interval (rliable:
:func:`~torchrl_impper.analysis.stats.iqm_with_ci`). With one run a group's interval is that
run's value. ``--plot FILE`` also draws one panel per task and one curve per scheme (IQM and its
band; a curve of one logged point is a marker with its interval) and writes the plotted numbers
next to it (``FILE`` with ``.json``). ``--reference TASK:GROUP=VALUE`` draws a dashed line at VALUE
in TASK's panel, in GROUP's colour (the paper's score, say).

    impper-train -m replay=per,impper seed=0,1,2 hydra.sweep.dir=multirun/cartpole
    impper-report multirun/cartpole
    impper-report multirun/cartpole --plot cartpole.png
    impper-report runs/ --metric train/episode_return --group replay.name algo.name
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_impper.analysis.curves import normalized_auc
from torchrl_impper.analysis.runs import Run, curves_on_grid, find_runs, group_runs
from torchrl_impper.analysis.stats import iqm_with_ci

# the columns of the table: name -> the per-run score from values[run, point] on shared frames
SCORES = {
    "final": lambda frames, values: values[:, -1],
    "best": lambda frames, values: values.max(axis=1),
    "auc": lambda frames, values: np.array([normalized_auc(frames, row) for row in values]),
}


def panels(runs: list[Run], task: str, group: list[str], metric: str) -> dict[str, dict[str, tuple]]:
    """``{task: {group: (frames, values[run, point])}}``, each group on the frames its runs share."""
    return {
        str(task_value): {
            "/".join(map(str, key)): curves_on_grid(members, metric)
            for key, members in group_runs(task_runs, *group).items()
        }
        for (task_value,), task_runs in group_runs(runs, task).items()
    }


def summary(curves: dict[str, dict[str, tuple]], reps: int) -> list[dict[str, Any]]:
    """One row per task and group: its runs, the last shared frame and each score's IQM and CI."""
    rows = []
    for task, groups in curves.items():
        for label, (frames, values) in groups.items():
            scores = {name: score(frames, values) for name, score in SCORES.items()}
            stats = iqm_with_ci(scores, reps=reps)
            rows.append(
                {"task": task, "group": label, "runs": len(values), "frame": int(frames[-1])}
                | {name: {"iqm": stats[name]["iqm"], "ci": stats[name]["ci"]} for name in SCORES}
            )
    return rows


def table(rows: list[dict[str, Any]], metric: str) -> str:
    """The rows as a Markdown table (IQM [95% CI] per score)."""
    head = ["task", "scheme", "runs", "last frame", *(f"{name} {metric}" for name in SCORES)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["task"], row["group"], str(row["runs"]), f"{row['frame']:,}"]
        cells += [f"{row[n]['iqm']:.4g} [{row[n]['ci'][0]:.4g}, {row[n]['ci'][1]:.4g}]" for n in SCORES]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(curves: dict[str, dict[str, tuple]], out: Path, metric: str, reps: int, references: list) -> dict:
    """One panel per task (:func:`~torchrl_impper.analysis.plotting.plot_iqm_curves`); writes
    ``out`` and the plotted numbers as ``out`` with ``.json``; returns those numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_impper.analysis.plotting import plot_iqm_curves

    fig, axes = plt.subplots(1, len(curves), figsize=(4.8 * len(curves), 3.8), squeeze=False)
    labels = sorted({label for groups in curves.values() for label in groups})
    colors = {label: f"C{i % 10}" for i, label in enumerate(labels)}  # one colour per group, every panel
    numbers = {}
    for ax, (task, groups) in zip(axes[0], curves.items(), strict=True):
        numbers[task] = plot_iqm_curves(ax, groups, reps=reps, colors=colors)
        ax.set_title(task)
        ax.set_xlabel("frames")
        ax.set_ylabel(f"{metric} (IQM, 95% CI)")
        for _, label, value in (r for r in references if r[0] == task):
            ax.axhline(value, color=colors[label], ls="--", lw=1)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    written = {"metric": metric, "panels": numbers, "references": references}
    out.with_suffix(".json").write_text(json.dumps(written, indent=1))
    return written


def reference(text: str) -> tuple[str, str, float]:
    """``TASK:GROUP=VALUE`` -> (task, group, value)."""
    try:
        where, value = text.rsplit("=", 1)
        task, group = where.rsplit(":", 1)
        return task, group, float(value)
    except ValueError:
        raise ValueError(f"--reference {text!r}: expected TASK:GROUP=VALUE, e.g. Hopper-v5:per=800") from None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="impper-report", description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="run folders, or folders that hold them")
    parser.add_argument("--metric", default="eval/return", help="a logged scalar, e.g. train/episode_return")
    parser.add_argument(
        "--group", nargs="+", default=["replay.name"], help="config keys: one row and curve each"
    )
    parser.add_argument("--task", default="env.name", help="config key: one panel each")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--plot", type=Path, help="also draw the curves into this image file")
    parser.add_argument("--reference", nargs="+", default=[], metavar="TASK:GROUP=VALUE")
    args = parser.parse_args(argv)
    try:
        references = [reference(text) for text in args.reference]
        if references and args.plot is None:
            raise ValueError("--reference draws into the plot: add --plot FILE")
        curves = panels(find_runs(*args.folders), args.task, args.group, args.metric)
        unknown = [f"{t}:{g}" for t, g, _ in references if g not in curves.get(t, {})]
        if unknown:
            raise ValueError(f"--reference {', '.join(unknown)}: no such panel and group in the runs")
    except (FileNotFoundError, KeyError, ValueError) as err:
        sys.exit(f"impper-report: error: {err.args[0] if isinstance(err, KeyError) else err}")
    print(table(summary(curves, args.reps), args.metric))
    if args.plot is not None:
        plot(curves, args.plot, args.metric, args.reps, references)
        print(f"wrote {args.plot} and {args.plot.with_suffix('.json')}")


if __name__ == "__main__":
    main()
