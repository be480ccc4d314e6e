"""Learning curves with confidence bands (matplotlib)."""

from __future__ import annotations

import numpy as np

from torchrl_impper.analysis.stats import iqm_curve


def plot_iqm_curves(
    ax,
    groups: dict[str, tuple[np.ndarray, np.ndarray]],
    *,
    reps: int = 2000,
    colors: dict[str, str] | None = None,
) -> dict[str, dict[str, list]]:
    """One line per group: the IQM over runs of ``values[run, point]`` at ``frames``, with its
    95% stratified-bootstrap band; the legend gives each group's number of runs. ``colors`` fixes
    a group's colour (the same scheme in every panel). A group logged at one frame only is drawn
    as a marker with its interval as an error bar. Returns the plotted numbers per group
    (``runs``, ``frames``, ``iqm``, ``ci_low``, ``ci_high``)."""
    plotted = {}
    for label, (frames, values) in groups.items():
        center, (low, high) = iqm_curve(values, reps=reps)
        color = (colors or {}).get(label)
        name = f"{label} (n={len(values)})"
        if len(frames) == 1:  # a line of one point draws nothing: a marker with its interval
            ax.errorbar(
                frames,
                center,
                yerr=[center - low, high - center],
                fmt="o",
                capsize=4,
                label=name,
                color=color,
            )
        else:
            (line,) = ax.plot(frames, center, label=name, color=color)
            ax.fill_between(frames, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        plotted[label] = {
            "runs": len(values),
            "frames": np.asarray(frames).tolist(),
            "iqm": center.tolist(),
            "ci_low": low.tolist(),
            "ci_high": high.tolist(),
        }
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return plotted
