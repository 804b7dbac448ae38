"""The robustness suite's tables and its Markdown page, in the paper's units (MSE x1e-3).

:class:`RobustnessTables` gives :class:`~skillformer_core.evaluation.robustness_result.RobustnessResult`
its tables -- rows = perturbation:level, columns = models; the skill with the largest increase per cell;
one per-skill table per model -- its one-line headline and the text of ``robustness.md``. Each table is a
header and rows of strings, so the project report renders the same cells as the page.
"""

from __future__ import annotations

from typing import Sequence

from .robustness_cells import CLEAN, MSE_SCALE, _finite

__all__ = ["RobustnessTables"]


class RobustnessTables:
    """The tables and page of a :class:`~skillformer_core.evaluation.robustness_result.RobustnessResult`.

    Built from the result's ``task``, ``skill_names``, ``models``, ``perturbations``, ``episodes``,
    ``active_source``, :meth:`cell`, :attr:`perturbed` and :meth:`largest_increase`.
    """

    def overall_table(self) -> tuple[list[str], list[list[str]]]:
        """Header and rows: perturbation, then per model "MSE mean ± std (change of the mean)" x1e-3."""
        header = ["perturbation", *self.models]
        rows = []
        for p in self.perturbations:
            cells = [p]
            for m in self.models:
                summary = self.cell(m, p).overall["mse"]
                text = summary.format(MSE_SCALE, 1)
                clean = self.cell(m, CLEAN).overall["mse"].mean
                if p != CLEAN and summary.count and _finite(clean):
                    text += f" ({(summary.mean - clean) * MSE_SCALE:+.1f})"
                cells.append(text)
            rows.append(cells)
        return header, rows

    def worst_skill_table(self) -> tuple[list[str], list[list[str]]]:
        """Header and rows: perturbation, then per model the skill with the largest increase and by how much."""
        header = ["perturbation", *self.models]
        rows = []
        for p in self.perturbed:
            cells = [p]
            for m in self.models:
                inc = self.largest_increase(m, p)
                cells.append("--" if inc is None else f"{inc.skill} {inc.increase * MSE_SCALE:+.1f}")
            rows.append(cells)
        return header, rows

    def skill_table(self, model: str) -> tuple[list[str], list[list[str]]]:
        """Header and rows of one model: perturbation, MSE mean per skill x1e-3, Overall; the skill with
        the largest increase of each row in bold."""
        header = ["perturbation", *self.skill_names, "Overall"]
        rows = []
        for p in self.perturbations:
            cell = self.cell(model, p)
            worst = None if p == CLEAN else self.largest_increase(model, p)
            cells = [p]
            for name in self.skill_names:
                s = cell.mse[name]
                text = "--" if not s.count else f"{s.mean * MSE_SCALE:.1f}"
                cells.append(f"**{text}**" if worst is not None and worst.skill == name else text)
            overall = cell.overall["mse"]
            cells.append("--" if not overall.count else f"{overall.mean * MSE_SCALE:.1f}")
            rows.append(cells)
        return header, rows

    def headline(self) -> str:
        largest = self.largest_increase()
        if largest is None:
            return "only the clean run: no perturbation to compare"
        return (f"largest per-skill increase over clean: {largest.skill} ({largest.model}, "
                f"{largest.perturbation}): {largest.clean_mse * MSE_SCALE:.1f} -> "
                f"{largest.perturbed_mse * MSE_SCALE:.1f} ({largest.increase * MSE_SCALE:+.1f}) x1e-3")

    def to_markdown(self, radar: str | None = None) -> str:
        lines = [
            f"# Robustness: {self.task}",
            "",
            f"- models: {', '.join(self.models)}; episodes: {len(self.episodes)} ({', '.join(self.episodes)}); "
            f"active skill source: {self.active_source}; perturbations: {len(self.perturbed)}",
            "- MSE ×10⁻³, mean ± std over all (episode, skill) pairs; in brackets the change of the mean "
            "against the same model's clean run.",
            f"- {self.headline().replace('x1e-3', '×10⁻³')}",
            "",
            "## Overall MSE (×10⁻³)",
            "",
        ]
        lines += _markdown_table(*self.overall_table())
        if self.perturbed:
            lines += ["", "## Skill with the largest increase over clean (MSE ×10⁻³)", ""]
            lines += _markdown_table(*self.worst_skill_table())
        for model in self.models:
            lines += ["", f"## Per skill: {model} (MSE ×10⁻³, mean over episodes; bold = largest increase)", ""]
            lines += _markdown_table(*self.skill_table(model))
        if radar:
            lines += ["", f"![robustness radar of {self.task}]({radar})"]
        return "\n".join(lines) + "\n"


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(row) + " |" for row in rows]
