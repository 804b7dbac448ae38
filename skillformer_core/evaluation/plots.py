"""Per-episode figures of predicted vs. target progress, one subplot per skill.

Each subplot shows the target (black, dashed) and the prediction (blue) of one skill over the
episode's ticks, a shaded band where the estimator held that skill active, and a vertical line at
each event detected for that skill (green: outcome +1, red: -1), labelled with the outcome. The
dotted lines at +-0.9 mark the Delay@0.9 level.

Figures are drawn with matplotlib's object API on an Agg canvas: no global backend is selected, no
pyplot state is touched, so plotting is safe in tests, servers and threads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import ConfigError
from .metrics import DELAY_THRESHOLD, SkillMetrics
from ..estimator.online import EventRecord

__all__ = ["plot_episode", "active_spans"]


def active_spans(active: np.ndarray, skill_index: int) -> list[tuple[int, int]]:
    """Half-open tick ranges ``[start, stop)`` where ``active == skill_index``."""
    mask = np.asarray(active) == skill_index
    if not mask.any():
        return []
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))  # +1 at starts, -1 at stops
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops)]


def plot_episode(
    path: str | Path,
    episode: str,
    skill_names: Sequence[str],
    progress: np.ndarray,
    targets: np.ndarray,
    active: np.ndarray,
    events: Sequence[EventRecord] = (),
    metrics: dict[str, SkillMetrics] | None = None,
    title: str | None = None,
    dpi: int = 100,
) -> Path:
    """Write the figure of one episode to ``path`` (PNG) and return the path.

    ``progress`` and ``targets`` are ``(T, S)``; ``active`` ``(T,)`` is the estimator's active skill per
    tick (-1 none).
    """
    progress = np.asarray(progress)
    targets = np.asarray(targets)
    if progress.ndim != 2 or progress.shape != targets.shape or progress.shape[1] != len(skill_names):
        raise ConfigError(
            f"plot of {episode!r}: progress {progress.shape} and targets {targets.shape} must be (T, "
            f"{len(skill_names)})"
        )
    num_ticks, num_skills = progress.shape
    ticks = np.arange(num_ticks)
    figure = Figure(figsize=(10.0, 1.6 * num_skills + 0.8), dpi=dpi)
    FigureCanvasAgg(figure)
    axes = figure.subplots(num_skills, 1, sharex=True, squeeze=False)[:, 0]
    for s, (ax, name) in enumerate(zip(axes, skill_names)):
        for start, stop in active_spans(active, s):
            ax.axvspan(start - 0.5, stop - 0.5, color="tab:orange", alpha=0.15, lw=0)
        for level in (DELAY_THRESHOLD, -DELAY_THRESHOLD):
            ax.axhline(level, color="0.6", lw=0.6, ls=":")
        ax.plot(ticks, targets[:, s], color="black", lw=1.2, ls="--", label="target")
        ax.plot(ticks, progress[:, s], color="tab:blue", lw=1.4, label="predicted")
        for event in events:
            if event.skill_index != s:
                continue
            color = "tab:green" if event.outcome > 0 else "tab:red"
            ax.axvline(event.tick, color=color, lw=1.2)
            ax.text(event.tick, 1.02, f"{event.outcome:+d}", color=color, fontsize=7, ha="center", va="bottom",
                    transform=ax.get_xaxis_transform())
        label = name
        if metrics is not None and name in metrics:
            m = metrics[name]
            r = "--" if np.isnan(m.pearson_r) else f"{m.pearson_r:.3f}"
            label = f"{name}  (MSE {m.mse * 1e3:.1f}e-3, r {r})"
        ax.set_title(label, fontsize=8, loc="left")
        ax.set_ylim(-1.1, 1.1)
        ax.tick_params(labelsize=7)
    axes[0].legend(loc="upper right", fontsize=7, frameon=False)
    axes[-1].set_xlabel("tick", fontsize=8)
    figure.suptitle(title or episode, fontsize=9)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png")
    return path
