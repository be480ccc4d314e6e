"""Learning curves with 95% confidence bands from any set of run folders (e.g. a Hydra multirun).

Finds every run folder under the given paths (a folder with ``config_resolved.yaml``), makes one
panel per task (``--task``, default ``env.name``) and one curve per group (``--group``, default
``replay.name``): the interquartile mean over the group's runs at each logged frame, with a
stratified-bootstrap 95% band (rliable). Runs in a group are cut to the frames they all logged.
Also writes the plotted numbers next to the figure (``<out>.json``).

    impper-train -m replay=per,impper seed=0,1,2,3,4 hydra.sweep.dir=multirun/cartpole
    python studies/plot.py multirun/cartpole --out cartpole.png
    python studies/plot.py runs/ --metric train/episode_return --group replay.name algo.name
    python studies/plot.py results/mujoco_study/runs --out results/mujoco_study/mujoco_study_curves.png \
        --reference Hopper-v5:per=800 Hopper-v5:impper=950     # the paper's values, dashed

``--reference TASK:GROUP=VALUE`` draws a dashed line at VALUE in TASK's panel, in GROUP's colour
(the paper's Table 8 best scores, say); the lines are listed in the JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchrl_impper.analysis.plotting import plot_iqm_curves  # noqa: E402
from torchrl_impper.analysis.runs import curves_on_grid, find_runs, group_runs  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--metric", default="eval/return", help="a logged scalar, e.g. train/episode_return")
    parser.add_argument("--group", nargs="+", default=["replay.name"], help="config keys, one curve each")
    parser.add_argument("--task", default="env.name", help="config key, one panel each")
    parser.add_argument("--out", type=Path, default=Path("curves.png"))
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--reference", nargs="+", default=[], metavar="TASK:GROUP=VALUE")
    args = parser.parse_args(argv)
    try:
        references = [_reference(text) for text in args.reference]
        runs = find_runs(*args.folders)
        tasks = group_runs(runs, args.task)
        panels = {
            task: {
                "/".join(map(str, key)): curves_on_grid(members, args.metric)
                for key, members in group_runs(task_runs, *args.group).items()
            }
            for (task,), task_runs in tasks.items()
        }
        unknown = [f"{t}:{g}" for t, g, _ in references if g not in panels.get(t, {})]
        if unknown:
            raise ValueError(f"--reference {', '.join(unknown)}: no such panel and group in the runs")
    except (FileNotFoundError, KeyError, ValueError) as err:
        sys.exit(f"plot.py: error: {err}")
    fig, axes = plt.subplots(1, len(panels), figsize=(4.8 * len(panels), 3.8), squeeze=False)
    labels = sorted({label for groups in panels.values() for label in groups})
    colors = {label: f"C{i % 10}" for i, label in enumerate(labels)}  # one colour per group, every panel
    numbers = {}
    for ax, (task, groups) in zip(axes[0], panels.items(), strict=True):
        numbers[str(task)] = plot_iqm_curves(ax, groups, reps=args.reps, colors=colors)
        ax.set_title(str(task))
        ax.set_xlabel("frames")
        ax.set_ylabel(f"{args.metric} (IQM, 95% CI)")
        for _, label, value in (r for r in references if r[0] == str(task)):
            ax.axhline(value, color=colors[label], ls="--", lw=1)
        for label, curve in numbers[str(task)].items():
            last = curve["iqm"][-1], curve["ci_low"][-1], curve["ci_high"][-1]
            print(  # the last frame shows a group cut short by a run still going
                f"{task} {label}: {curve['runs']} runs, last IQM {last[0]:.4g} [{last[1]:.4g}, {last[2]:.4g}]"
                f" at frame {curve['frames'][-1]:g}"
            )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    numbers_file = {"metric": args.metric, "panels": numbers, "references": references}
    args.out.with_suffix(".json").write_text(json.dumps(numbers_file, indent=1))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")


def _reference(text: str) -> tuple[str, str, float]:
    """``TASK:GROUP=VALUE`` -> (task, group, value)."""
    try:
        where, value = text.rsplit("=", 1)
        task, group = where.rsplit(":", 1)
        return task, group, float(value)
    except ValueError:
        raise ValueError(f"--reference {text!r}: expected TASK:GROUP=VALUE, e.g. Hopper-v5:per=800") from None


if __name__ == "__main__":
    main()
