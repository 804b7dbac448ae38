"""The robustness suite's figure, ``radar_<task>.png``, and the short skill labels it uses.

Left, as in the paper: one spoke per perturbation, one polygon per model (its overall MSE; closer to the
centre is better), its clean value as a dashed circle, and at each spoke a letter in the model's colour
naming the skill with the largest error increase over clean. Right: the skills as spokes for the model
and perturbation with the largest per-skill increase, clean dashed; that skill is starred and named in
the title.

The radius is ``log10(1 + MSE x1e3)`` with ticks labelled in MSE x1e-3: blackouts raise the error by
orders of magnitude, which a linear radius would turn into one spike and a dot.
"""

from __future__ import annotations

import io
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from ..fsutil import atomic_write_bytes as _atomic_write_bytes
from .robustness_cells import CLEAN, MSE_SCALE, _finite

if TYPE_CHECKING:
    from .robustness_result import RobustnessResult

__all__ = ["skill_letters", "plot_radar"]


def skill_letters(skill_names: Sequence[str]) -> dict[str, str]:
    """Short labels for the figure, like the paper's R / A / S / T / I / W.

    The verb's initial plus the skill's digits (``"reach box 2"`` -> ``R2``); where two skills would
    share one, the initials of every word (``"reach bulb"`` -> ``RB``, ``"reach lamp socket"`` -> ``RLS``),
    and a counter if even those collide.
    """
    def digits(name: str) -> str:
        return "".join(re.findall(r"\d+", name))

    def initials(name: str, every_word: bool) -> str:
        words = [w for w in re.split(r"\s+", name.strip()) if w and not w.isdigit()]
        letters = "".join(w[0] for w in (words if every_word else words[:1])).upper() or "?"
        return letters + digits(name)

    short = {name: initials(name, every_word=False) for name in skill_names}
    for every_word in (True, None):
        counts: dict[str, int] = {}
        for value in short.values():
            counts[value] = counts.get(value, 0) + 1
        clashing = [name for name in skill_names if counts[short[name]] > 1]
        if not clashing:
            break
        for i, name in enumerate(clashing):
            short[name] = initials(name, every_word=True) if every_word else f"{short[name]}{i + 1}"
    return short


def _radius(mse: np.ndarray | float) -> np.ndarray:
    """Radial coordinate of an MSE (raw units): log10(1 + MSE x1e3), 0 at the centre."""
    return np.log10(1.0 + np.maximum(np.asarray(mse, dtype=np.float64), 0.0) * MSE_SCALE)


def _radial_ticks(ax: Any, top: float) -> None:
    values = [v for v in (0.0, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0) if v <= max(top, 1.0) * 1.05]
    ax.set_yticks(np.log10(1.0 + np.asarray(values)))
    ax.set_yticklabels([f"{v:g}" for v in values], fontsize=6, color="0.4")
    ax.set_ylim(0.0, float(np.log10(1.0 + max(top, 1.0))) + 0.3)  # room for the letters outside


def _closed(values: Sequence[float]) -> np.ndarray:
    return np.concatenate([values, values[:1]])


def plot_radar(result: RobustnessResult, path: str | Path, dpi: int = 110) -> Path:
    """Write the task's robustness figure (see the module docstring) to ``path`` atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # matplotlib only when drawing
    from matplotlib.figure import Figure

    path = Path(path)
    letters = skill_letters(result.skill_names)
    largest = result.largest_increase()
    colors = [f"C{i % 10}" for i in range(len(result.models))]
    figure = Figure(figsize=(13.0, 6.4), dpi=dpi)
    FigureCanvasAgg(figure)
    left = figure.add_subplot(1, 2, 1, projection="polar")
    right = figure.add_subplot(1, 2, 2, projection="polar")

    # Left: spokes = perturbations, polygons = models (overall MSE), clean dashed, letters = worst skill.
    spokes = list(result.perturbed)
    n = max(len(spokes), 1)
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    circle = np.linspace(0.0, 2.0 * np.pi, 181)
    top = 0.0
    for model, color in zip(result.models, colors):
        clean = result.cell(model, CLEAN).overall["mse"].mean
        values = np.array([result.cell(model, p).overall["mse"].mean for p in spokes], dtype=np.float64)
        top = max(top, np.nanmax(np.append(values, clean)) * MSE_SCALE)
        if _finite(clean):
            left.plot(circle, np.full_like(circle, _radius(clean)), color=color, lw=0.9, ls="--")
        if spokes:
            left.plot(_closed(angles), _closed(_radius(values)), color=color, lw=1.6, marker="o", ms=3,
                      label=f"{model} (clean {clean * MSE_SCALE:.1f})")
            left.fill(_closed(angles), _closed(_radius(values)), color=color, alpha=0.06)
    _radial_ticks(left, top)
    for i, (model, color) in enumerate(zip(result.models, colors)):
        for angle, p in zip(angles, spokes):
            inc = result.largest_increase(model, p)
            if inc is None:
                continue
            shift = (i - (len(result.models) - 1) / 2.0) * 0.07  # side by side when several models
            radius = float(_radius(result.cell(model, p).overall["mse"].mean))  # just outside the point
            left.text(angle + shift, radius + 0.18, letters[inc.skill], color=color, fontsize=8,
                      fontweight="bold", ha="center", va="center", zorder=6)
    if largest is not None:
        k = spokes.index(largest.perturbation)
        m = result.models.index(largest.model)
        left.plot([angles[k]], [_radius(result.cell(largest.model, largest.perturbation).overall["mse"].mean)],
                  marker="*", ms=16, color=colors[m], markeredgecolor="black", zorder=5, ls="none")
    left.set_xticks(angles if spokes else [])
    left.set_xticklabels(spokes, fontsize=7)
    left.tick_params(axis="x", pad=8)
    left.set_title("overall MSE ×10⁻³ per perturbation (log radius; closer to the centre is better);\n"
                   "dashed: clean; letters: skill with the largest increase", fontsize=8, pad=18)
    key = ", ".join(f"{letters[s]} = {s}" for s in result.skill_names)
    handles, labels = left.get_legend_handles_labels()
    if handles:
        left.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=7, frameon=False,
                    ncol=min(3, len(handles)), title=key, title_fontsize=7)

    # Right: spokes = skills for the worst (model, perturbation); clean dashed; the worst skill starred.
    skill_angles = np.linspace(0.0, 2.0 * np.pi, len(result.skill_names), endpoint=False)
    focus_model = largest.model if largest is not None else result.models[0]
    focus_color = colors[result.models.index(focus_model)]
    clean_cell = result.cell(focus_model, CLEAN)
    clean_values = np.array([clean_cell.mse[s].mean for s in result.skill_names], dtype=np.float64)
    right.plot(_closed(skill_angles), _closed(_radius(np.nan_to_num(clean_values))), color="black", lw=1.2,
               ls="--", label=f"{focus_model}, clean")
    top = np.nanmax(clean_values) * MSE_SCALE if np.isfinite(clean_values).any() else 1.0
    if largest is not None:
        cell = result.cell(focus_model, largest.perturbation)
        values = np.array([cell.mse[s].mean for s in result.skill_names], dtype=np.float64)
        top = max(top, np.nanmax(values) * MSE_SCALE)
        right.plot(_closed(skill_angles), _closed(_radius(np.nan_to_num(values))), color=focus_color, lw=1.6,
                   marker="o", ms=3, label=f"{focus_model}, {largest.perturbation}")
        right.fill(_closed(skill_angles), _closed(_radius(np.nan_to_num(values))), color=focus_color, alpha=0.08)
        s = result.skill_names.index(largest.skill)
        right.plot([skill_angles[s]], [_radius(largest.perturbed_mse)], marker="*", ms=18, color=focus_color,
                   markeredgecolor="black", zorder=5, ls="none",
                   label=f"largest increase: {largest.skill} ({largest.increase * MSE_SCALE:+.1f})")
    _radial_ticks(right, top)
    right.set_xticks(skill_angles)
    right.set_xticklabels([f"{letters[s]}: {s}" for s in result.skill_names], fontsize=7)
    for tick, name in zip(right.get_xticklabels(), result.skill_names):
        if largest is not None and name == largest.skill:
            tick.set_fontweight("bold")
            tick.set_color(focus_color)
    right.tick_params(axis="x", pad=8)
    right.set_title("per-skill MSE ×10⁻³ (log radius)", fontsize=8, pad=18)
    right.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=7, frameon=False)

    if largest is None:
        title = f"Robustness: {result.task} (clean only)"
    else:
        title = (f"Robustness: {result.task} -- largest increase over clean: {largest.skill} "
                 f"({letters[largest.skill]}) under {largest.perturbation}, {largest.model}: "
                 f"{largest.clean_mse * MSE_SCALE:.1f} → {largest.perturbed_mse * MSE_SCALE:.1f} ×10⁻³")
    figure.suptitle(title, fontsize=10, y=0.98)
    figure.subplots_adjust(left=0.05, right=0.95, top=0.80, bottom=0.2, wspace=0.35)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return _atomic_write_bytes(path, buffer.getvalue())
