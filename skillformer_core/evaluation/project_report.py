"""The project's results report: one Markdown and one self-contained HTML file from what has been run.

:func:`build_report` reads the outputs the other tools write and turns each into a section:

==================  ===============================================  ===================================
section             input                                            written by
==================  ===============================================  ===================================
Results             ``<results>/results.json``, ``train_cost.json``  ``make results``
Progress per skill  ``<results>/<task>/<method>/`` plots or raw      ``make results`` / ``make demo``
                    curves (``predictions/*.npz`` + report.json),
                    else the demo evaluation's
Demo evaluation     ``<demo>/<task>/report.json`` and plots          ``make demo``
Robustness          ``<robustness>/<task>/robustness.json``, radar   ``make robustness``
Latency/throughput  ``<benchmarks>/*.json``                          ``benchmarks/*.py --out``
Training cost       ``<checkpoints>/*/train_cost.json``              ``scripts/train_and_ship.sh``
==================  ===============================================  ===================================

A section whose input is missing says so, with the command that produces it ("not run: run ``make
results``"), so a report can be written on a fresh clone from the shipped checkpoints alone. The report
is a small document model (:class:`Text`, :class:`Table`, :class:`Figure` blocks in :class:`Section`\\ s)
rendered twice: ``report.md`` (figures copied next to it under ``img/``) and ``report.html`` (figures
embedded as base64 PNG, no external file, script or stylesheet). Both are written atomically.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
import os
import platform
import re
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Union

from .. import __version__
from ..errors import ConfigError, DatasetError
from ..fsutil import atomic_write_bytes as _atomic_write_bytes

__all__ = [
    "Text",
    "Table",
    "Figure",
    "Section",
    "Report",
    "ReportInputs",
    "build_report",
    "write_report",
    "NOT_RUN",
]

#: what each missing input's section says, with the command that produces the input
NOT_RUN = {
    "results": "not run: run `make results` (trains every ablation, then writes artifacts/results/results.json)",
    "progress": "not run: run `make results` or `make demo` (both write per-episode progress plots)",
    "demo": "not run: run `make demo` (evaluates the shipped checkpoints on the sample recordings)",
    "robustness": "not run: run `make robustness` (the whole paper suite for every checkpoint; "
                  "see the README's Robustness section)",
    "benchmarks": "not run: run `.venv/bin/python benchmarks/bench_online.py --ticks 200 --sizes cpu_default "
                  "--out artifacts/benchmarks/bench_online.json` (other benchmarks/*.py print JSON that can be "
                  "saved under artifacts/benchmarks/ too)",
    "training": "no train_cost.json under the checkpoints directory: run `make checkpoints`",
}


# --------------------------------------------------------------------------------------- document


@dataclass(frozen=True)
class Text:
    """A paragraph; inline ``code`` and **bold** are rendered in both formats."""

    text: str


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class Figure:
    """A PNG image (its bytes) with a file name for the Markdown copy and a caption."""

    name: str
    png: bytes = field(repr=False)
    caption: str = ""


Block = Union[Text, Table, Figure]


@dataclass
class Section:
    title: str
    blocks: list[Block] = field(default_factory=list)
    level: int = 2


@dataclass
class Report:
    title: str
    sections: list[Section]

    @property
    def figures(self) -> list[Figure]:
        return [b for s in self.sections for b in s.blocks if isinstance(b, Figure)]

    def to_markdown(self, image_dir: str = "img") -> str:
        lines = [f"# {self.title}", ""]
        for section in self.sections:
            lines += ["#" * section.level + " " + section.title, ""]
            for block in section.blocks:
                lines += _markdown_block(block, image_dir) + [""]
        return "\n".join(lines).rstrip("\n") + "\n"

    def to_html(self) -> str:
        body = [f"<h1>{_inline_html(self.title)}</h1>"]
        toc = [f'<li><a href="#s{i}">{_inline_html(s.title)}</a></li>'
               for i, s in enumerate(self.sections) if s.level == 2]
        if toc:
            body.append('<nav><ul>' + "".join(toc) + "</ul></nav>")
        for i, section in enumerate(self.sections):
            tag = f"h{min(max(section.level, 2), 6)}"
            body.append(f'<{tag} id="s{i}">{_inline_html(section.title)}</{tag}>')
            body += [_html_block(block) for block in section.blocks]
        return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
                f"<title>{html.escape(self.title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
                + "\n".join(body) + "\n</body>\n</html>\n")


_CSS = (
    "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1200px;margin:2em auto;"
    "padding:0 1em;color:#222;line-height:1.45}"
    "table{border-collapse:collapse;margin:0.6em 0 1.2em;font-size:0.86em}"
    "th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}"
    "th{background:#f2f2f2}tr:nth-child(even) td{background:#fafafa}"
    "code{background:#f4f4f4;padding:0 3px;border-radius:3px}"
    "figure{margin:0.8em 0 1.6em}figure img{max-width:100%;border:1px solid #ddd}"
    "figcaption{font-size:0.85em;color:#555}.missing{color:#a33;font-style:italic}"
    "nav ul{columns:2;font-size:0.9em}"
)

_INLINE = re.compile(r"`([^`]+)`|\*\*([^*]+)\*\*")


def _inline_html(text: str) -> str:
    out, last = [], 0
    for match in _INLINE.finditer(text):
        out.append(html.escape(text[last:match.start()]))
        if match.group(1) is not None:
            out.append(f"<code>{html.escape(match.group(1))}</code>")
        else:
            out.append(f"<strong>{html.escape(match.group(2))}</strong>")
        last = match.end()
    out.append(html.escape(text[last:]))
    return "".join(out)


def _markdown_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _markdown_block(block: Block, image_dir: str) -> list[str]:
    if isinstance(block, Text):
        return [block.text]
    if isinstance(block, Table):
        lines = ["| " + " | ".join(map(_markdown_cell, block.header)) + " |", "|" + "---|" * len(block.header)]
        return lines + ["| " + " | ".join(map(_markdown_cell, row)) + " |" for row in block.rows]
    return [f"![{Path(block.name).stem}]({image_dir}/{block.name})"] + ([f"*{block.caption}*"] if block.caption else [])


def _html_block(block: Block) -> str:
    if isinstance(block, Text):
        css = ' class="missing"' if block.text.startswith(("not run", "no ")) else ""
        return f"<p{css}>{_inline_html(block.text)}</p>"
    if isinstance(block, Table):
        head = "".join(f"<th>{_inline_html(h)}</th>" for h in block.header)
        rows = "".join("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in row) + "</tr>" for row in block.rows)
        return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"
    data = base64.b64encode(block.png).decode("ascii")
    caption = f"<figcaption>{_inline_html(block.caption)}</figcaption>" if block.caption else ""
    return (f'<figure><img alt="{html.escape(block.caption or block.name)}" '
            f'src="data:image/png;base64,{data}">{caption}</figure>')


# --------------------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class ReportInputs:
    """Where each section's input lives; ``None`` or a missing path = that section was not run."""

    results: Path | None = None  # make results: results.json, train_cost.json, <task>/<method>/
    robustness: Path | None = None  # make robustness: <task>/robustness.json + radar_<task>.png
    benchmarks: Path | None = None  # *.json from benchmarks/*.py
    checkpoints: Path | None = None  # */train_cost.json
    demo: Path | None = None  # make demo: <task>/report.json + plots/
    plots_per_task: int = 1  # example episodes per task in "Progress per skill"


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"Could not read {path}: {exc}") from None


def _is_dir(path: Path | None) -> bool:
    return path is not None and Path(path).is_dir()


def _summary(data: Mapping[str, Any] | None, scale: float = 1.0, digits: int = 1) -> str:
    """``mean ± std`` of a serialised :class:`~skillformer_core.evaluation.metrics.Summary` (``--`` if undefined)."""
    if not data or not data.get("count") or data.get("mean") is None:
        return "--"
    std = data.get("std") or 0.0
    return f"{data['mean'] * scale:.{digits}f} ± {std * scale:.{digits}f}"


def _steps(cost: Mapping[str, Any]) -> str:
    step = str(cost.get("step", ""))
    digits = step.removeprefix("step_").lstrip("0")
    return digits or ("0" if step else "?")


def _cost_text(cost: Mapping[str, Any] | None) -> str:
    if not cost:
        return "--"
    seconds = cost.get("train_seconds")
    minutes = f"{seconds / 60:.1f} min" if isinstance(seconds, (int, float)) else "?"
    return f"{_steps(cost)} steps, {minutes}"


def _png(path: Path) -> bytes:
    data = path.read_bytes()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise DatasetError(f"{path} is not a PNG image")
    return data


def _safe(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text) or "x"


# --------------------------------------------------------------------------------------- sections


def results_section(results: Path | None) -> Section:
    section = Section("Results (held-out test split)")
    path = None if results is None else Path(results) / "results.json"
    if path is None or not path.is_file():
        section.blocks.append(Text(NOT_RUN["results"]))
        return section
    data = _read_json(path)
    costs_path = Path(results) / "train_cost.json"
    costs = _read_json(costs_path) if costs_path.is_file() else {}
    section.blocks.append(Text(
        "Causal evaluation as deployed (the active skill from the estimator's own events), mean ± std over "
        "held-out episodes; Delay@0.9 in ticks (25 Hz synchronized sets), MSE ×10⁻³. Source: "
        f"`{path}`."))
    rows = []
    for task, methods in data.get("tasks", {}).items():
        for label, entry in methods.items():
            agg = entry.get("aggregate", {})
            per_skill = agg.get("per_skill", {})
            key = max(per_skill, key=lambda s: per_skill[s]["mse"].get("mean") or -1.0, default=None)
            key_text = "--" if key is None else f"{key} {_summary(per_skill[key]['mse'], 1e3)}"
            overall = agg.get("overall", {})
            rows.append((task, label, str(entry.get("num_episodes", "?")), _summary(overall.get("delay_ticks"), 1, 2),
                         _summary(overall.get("mse"), 1e3), _summary(overall.get("pearson_r"), 1, 3), key_text,
                         _cost_text(costs.get(f"{task}/{label}"))))
    section.blocks.append(Table(("task", "method", "episodes", "Delay@0.9 ↓", "MSE ×10⁻³ ↓", "Pearson r ↑",
                                 "key skill (highest MSE ×10⁻³)", "training cost"), tuple(rows)))
    for task, methods in data.get("tasks", {}).items():
        skills: list[str] = []
        for entry in methods.values():
            skills += [s for s in entry.get("aggregate", {}).get("per_skill", {}) if s not in skills]
        table_rows = []
        for label, entry in methods.items():
            agg = entry.get("aggregate", {})
            table_rows.append((label, *(_summary(agg.get("per_skill", {}).get(s, {}).get("mse"), 1e3) for s in skills),
                               _summary(agg.get("overall", {}).get("mse"), 1e3)))
        section.blocks += [Text(f"**{task}**: MSE ×10⁻³ per skill"),
                           Table(("method", *skills, "Overall"), tuple(table_rows))]
    return section


def _method_dirs(root: Path) -> list[Path]:
    """The evaluation directories one level under ``root`` (``<results>/<task>/<method>/``, ``<demo>/<task>/``)."""
    return sorted(p.parent for p in root.glob("*/report.json"))


def _episode_figures(report_dir: Path, limit: int, scratch: Path) -> list[tuple[str, bytes]]:
    """Up to ``limit`` (episode, PNG) of one evaluation: its plots, else drawn from its raw curves."""
    plots = sorted((report_dir / "plots").glob("*.png")) if (report_dir / "plots").is_dir() else []
    if plots:
        return [(p.stem, _png(p)) for p in plots[:limit]]
    predictions = sorted((report_dir / "predictions").glob("*.npz")) if (report_dir / "predictions").is_dir() else []
    if not predictions:
        return []
    import numpy as np

    from .plots import plot_episode  # matplotlib only when a figure has to be drawn

    report = _read_json(report_dir / "report.json")
    by_episode = {e.get("episode"): e for e in report.get("episodes", [])}
    out = []
    for path in predictions[:limit]:
        with np.load(path) as curves:
            names = [str(s) for s in curves["skill_names"]]
            episode = by_episode.get(path.stem, {})
            events = [_PlotEvent(int(e["skill_index"]), int(e["outcome"]), int(e["tick"]))
                      for e in episode.get("events", [])]
            target = scratch / f"{_safe(report_dir.name)}_{path.stem}.png"
            plot_episode(target, path.stem, names, curves["progress"], curves["targets"], curves["active"], events,
                         title=f"{path.stem} ({report.get('task', {}).get('name', '')}, "
                               f"{report.get('label') or report_dir.name}, {report.get('active_source', '')})")
        out.append((path.stem, _png(target)))
    return out


@dataclass(frozen=True)
class _PlotEvent:
    """The three fields of an event the episode figure draws."""

    skill_index: int
    outcome: int
    tick: int


def progress_section(results: Path | None, demo: Path | None, per_task: int, scratch: Path) -> Section:
    section = Section("Progress per skill (example episodes)")
    sources = []
    if results is not None and (Path(results) / "results.json").is_file():
        data = _read_json(Path(results) / "results.json")
        for task, methods in data.get("tasks", {}).items():
            label = "SkillFormer" if "SkillFormer" in methods else next(iter(methods), None)
            for d in _method_dirs(Path(results) / task) if (Path(results) / task).is_dir() else []:
                info = _read_json(d / "report.json")
                if info.get("label") == label:
                    sources.append((task, label, d, "held-out test split"))
                    break
    if not sources and _is_dir(demo):
        for d in _method_dirs(Path(demo)):
            info = _read_json(d / "report.json")
            sources.append((info.get("task", {}).get("name", d.name), info.get("label") or d.name, d,
                            "sample recording"))
    blocks: list[Block] = []
    for task, label, report_dir, what in sources:
        for episode, png in _episode_figures(report_dir, per_task, scratch):
            blocks.append(Figure(f"progress_{_safe(task)}_{_safe(episode)}.png", png,
                                 f"{task}, {label}, {episode} ({what}): predicted (blue) vs. target (dashed) "
                                 "progress per skill, events as vertical lines, the estimator's active skill shaded"))
    section.blocks = blocks or [Text(NOT_RUN["progress"])]
    return section


def demo_section(demo: Path | None) -> Section:
    section = Section("Demo evaluation (sample recordings)")
    dirs = _method_dirs(Path(demo)) if _is_dir(demo) else []
    if not dirs:
        section.blocks.append(Text(NOT_RUN["demo"]))
        return section
    rows = []
    for d in dirs:
        r = _read_json(d / "report.json")
        overall = r.get("aggregate", {}).get("overall", {})
        events = sum(len(e.get("events", [])) for e in r.get("episodes", []))
        ticks = sum(int(e.get("num_ticks", 0)) for e in r.get("episodes", []))
        latency = r.get("latency", {}) or {}
        lat = ("--" if latency.get("p50_ms") is None
               else f"{latency['p50_ms']:.1f} / {latency['p99_ms']:.1f}")
        rows.append((r.get("task", {}).get("name", d.name), r.get("label") or "", Path(r.get("checkpoint") or "").name,
                     str(ticks), _summary(overall.get("delay_ticks"), 1, 2), _summary(overall.get("mse"), 1e3),
                     _summary(overall.get("pearson_r"), 1, 3), str(events), lat))
    section.blocks += [
        Text("One synthetic sample recording per task (`bags/`), exported and replayed through the online "
             "estimator with the shipped checkpoint; a single episode, so ± is over its skills only in Overall."),
        Table(("task", "method", "checkpoint", "ticks", "Delay@0.9", "MSE ×10⁻³", "Pearson r", "events",
               "latency p50 / p99 ms"), tuple(rows)),
    ]
    return section


def robustness_section(robustness: Path | None) -> Section:
    from .robustness import load_result

    section = Section("Robustness")
    files = []
    if _is_dir(robustness):
        root = Path(robustness)
        files = sorted(root.glob("*/robustness.json")) or sorted(root.glob("robustness.json"))
    if not files:
        section.blocks.append(Text(NOT_RUN["robustness"]))
        return section
    section.blocks.append(Text(
        "The paper's perturbations at test time (brightness, hue, blur, sampling speed, frame reversal, h-flip, "
        "h-flip + swap, tactile blackout, event-memory blackout, event jitter), overall MSE ×10⁻³ (mean ± std "
        "over (episode, skill) pairs; in brackets the change against clean), and the skill whose MSE rose most."))
    for path in files:
        result = load_result(path)
        section.blocks.append(Text(
            f"**{result.task}** ({len(result.episodes)} episodes, {len(result.perturbed)} perturbations, "
            f"{result.environment.get('created_utc', '?')}): {result.headline().replace('x1e-3', '×10⁻³')}"))
        header, rows = result.overall_table()
        section.blocks.append(Table(tuple(header), tuple(tuple(r) for r in rows)))
        if result.perturbed:
            header, rows = result.worst_skill_table()
            section.blocks += [Text("Skill with the largest increase over clean (MSE ×10⁻³):"),
                               Table(tuple(header), tuple(tuple(r) for r in rows))]
        radar = path.parent / f"radar_{result.task}.png"
        if radar.is_file():
            section.blocks.append(Figure(f"radar_{_safe(result.task)}.png", _png(radar),
                                         f"{result.task}: overall MSE per perturbation and model (left), per skill "
                                         "for the largest increase (right); closer to the centre is better"))
    return section


def _online_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    machine = doc.get("machine", {})
    rows = []
    for size, entry in doc.get("results", {}).items():
        for task, r in entry.get("tasks", {}).items():
            def ms(variant: str) -> str:
                v = r.get(variant) or {}
                return "--" if v.get("p50_ms") is None else f"{v['p50_ms']:.1f} / {v['p99_ms']:.1f}"

            ratio = r.get("naive_over_cache_p50")
            bf16 = r.get("fp32_over_bf16_p50")
            rows.append((size, task, str(r.get("skills", "?")), str(r.get("memory_slots", "?")), ms("cache"),
                         ms("cache_raw"), ms("naive"), ms("cache_bf16"),
                         "--" if ratio is None else f"{ratio:.2f}x", "--" if bf16 is None else f"{bf16:.2f}x"))
    load = doc.get("load_average_before")
    return [
        Text(f"`{name}`: per-tick latency of the online estimator (all skills queried, task K), p50 / p99 ms over "
             f"{doc.get('ticks', '?')} ticks; machine {machine.get('platform', '?')}, torch {machine.get('torch', '?')}, "
             f"{machine.get('threads', '?')} threads, load average before "
             f"{', '.join(f'{x:.2f}' for x in load) if isinstance(load, list) else '?'}."),
        Table(("size", "task", "skills", "K", "cache", "cache + resize", "naive re-encode", "cache bf16",
               "naive / cache", "fp32 / bf16"), tuple(rows)),
    ]


def _ms_row(stats: Mapping[str, Any]) -> tuple[str, str, str]:
    def f(key: str) -> str:
        v = stats.get(key)
        return "--" if not isinstance(v, (int, float)) else f"{v:.1f}"
    return f("p50_ms"), f("p99_ms"), str(stats.get("n", "?"))


def _pipeline_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    rows = []
    for task, value in doc.get("tasks", {}).items():
        # {task: result} (one setting) or {task: {"policy/precision": result}} (--settings side by side)
        per_setting = {"approximate/fp32": value} if "end_to_end" in value else value
        for setting, r in per_setting.items():
            if not isinstance(r, Mapping):
                continue
            e2e, compute = r.get("end_to_end", {}), r.get("compute", {})
            rows.append((task, setting, str(r.get("progress_messages", "?")), *_ms_row(e2e)[:2],
                         *_ms_row(compute)[:2]))
    load = doc.get("load_before")
    return [
        Text(f"`{name}`: end-to-end latency while a sample recording plays at 1x through skillformer-sync and "
             "skillformer-infer (arrival of the newest sensor message of a tick -> arrival of its progress, both "
             "seen by one listener), and the node's compute per tick, p50 / p99 ms; load average before "
             f"{', '.join(f'{x:.2f}' for x in load) if isinstance(load, list) else '?'}. Target: end-to-end p99 "
             "<= 25 ms."),
        Table(("task", "sync policy / precision", "progress msgs", "e2e p50", "e2e p99", "compute p50",
               "compute p99"), tuple(rows)),
    ]


def _sync_wait_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    rows = []
    for setting, r in doc.get("settings", {}).items():
        same = r.get("same_sets_as_exact")
        rows.append((setting, str(r.get("sets", "?")), *(f"{r.get(k, float('nan')):.1f}" for k in
                                                          ("p50_ms", "p90_ms", "p99_ms", "spread_p50_ms",
                                                           "spread_p99_ms")),
                     "--" if same is None else ("yes" if same else "no"), str(r.get("bound_violations", "?"))))
    return [
        Text(f"`{name}`: how long the synchronizer holds a set back after its newest member arrived, and the "
             f"sets' stamp spread, replayed deterministically from {len(doc.get('bags', []))} recordings (ms)."),
        Table(("setting", "sets", "wait p50", "wait p90", "wait p99", "spread p50", "spread p99",
               "same sets as exact", "bound violations"), tuple(rows)),
    ]


def _soak_benchmark(doc: Mapping[str, Any], name: str) -> list[Block]:
    rows = []
    for criterion, r in doc.get("criteria", {}).items():
        if isinstance(r, Mapping):
            value = r.get("value")
            rows.append((criterion, "--" if value in (None, "") else (f"{value:.4g}" if isinstance(value, float)
                                                                       else str(value)),
                         "--" if r.get("limit") in (None, "") else str(r.get("limit")),
                         "pass" if r.get("ok") else "FAIL"))
    run_s = doc.get("run_s")
    return [
        Text(f"`{name}`: the nodes against fake drivers at 30 / 25 / 25 Hz for "
             f"{'?' if not isinstance(run_s, (int, float)) else f'{run_s / 60:.1f}'} min; overall: "
             f"{'pass' if doc.get('ok') else 'FAIL'}."),
        Table(("criterion", "measured", "limit", "result"), tuple(rows)),
    ]


_BENCHMARK_RENDERERS = {
    "online_estimator_tick_latency": _online_benchmark,
    "bench_pipeline": _pipeline_benchmark,
    "bench_sync_wait": _sync_wait_benchmark,
    "bench_soak": _soak_benchmark,
}


def _leaves(value: Any, prefix: str = "") -> Iterable[tuple[str, str]]:
    if isinstance(value, Mapping):
        for key, item in value.items():
            yield from _leaves(item, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(value, list) and len(value) <= 8 and all(isinstance(v, (int, float)) for v in value):
        yield prefix, ", ".join(f"{v:g}" for v in value)
    elif isinstance(value, list):
        for i, item in enumerate(value[:8]):
            yield from _leaves(item, f"{prefix}[{i}]")
    elif isinstance(value, bool) or value is None:
        yield prefix, str(value)
    elif isinstance(value, (int, float)):
        yield prefix, f"{value:.4g}" if isinstance(value, float) and math.isfinite(value) else str(value)
    elif isinstance(value, str) and len(value) <= 80:
        yield prefix, value


def benchmarks_section(benchmarks: Path | None, max_rows: int = 40) -> Section:
    section = Section("Latency and throughput (benchmarks)")
    files = sorted(Path(benchmarks).glob("*.json")) if _is_dir(benchmarks) else []
    if not files:
        section.blocks.append(Text(NOT_RUN["benchmarks"]))
        return section
    for path in files:
        doc = _read_json(path)
        renderer = _BENCHMARK_RENDERERS.get(doc.get("benchmark")) if isinstance(doc, Mapping) else None
        if renderer is not None:
            section.blocks += renderer(doc, path.name)
            continue
        leaves = list(_leaves(doc))
        shown = leaves[:max_rows]
        more = f" (first {max_rows} of {len(leaves)} values)" if len(leaves) > max_rows else ""
        section.blocks += [Text(f"`{path.name}`{more}:"), Table(("value", path.stem), tuple(shown))]
    return section


def training_section(checkpoints: Path | None) -> Section:
    section = Section("Training cost")
    files = sorted(Path(checkpoints).glob("*/train_cost.json")) if _is_dir(checkpoints) else []
    if not files:
        section.blocks.append(Text(NOT_RUN["training"]))
        return section
    rows = []
    for path in files:
        cost = _read_json(path)
        seconds = cost.get("train_seconds")
        rows.append((path.parent.name, str(cost.get("config", "")), _steps(cost),
                     "?" if not isinstance(seconds, (int, float)) else f"{seconds / 60:.1f}",
                     str(cost.get("train_args") or "")))
    section.blocks += [
        Text("Wall time of each shipped checkpoint's training (`train_cost.json`, written by "
             "`scripts/train_and_ship.sh`) on the machine that trained it; the project's CPU checkpoints were "
             "trained on a shared 2-core CPU machine, so times vary with its load."),
        Table(("checkpoint", "config", "steps", "train time (min)", "extra arguments"), tuple(rows)),
    ]
    return section


def _machine() -> str:
    import numpy as np
    import torch

    return (f"{platform.platform()}, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}, torch {torch.__version__}, "
            f"numpy {np.__version__}, skillformer {__version__}")


def build_report(inputs: ReportInputs, title: str = "SkillFormer-ROS report") -> Report:
    """Every section from ``inputs``; missing inputs become "not run" sections, never errors."""
    if inputs.plots_per_task < 0:
        raise ConfigError(f"ReportInputs.plots_per_task must be >= 0, got {inputs.plots_per_task}")
    created = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    about = Section("About this report", [
        Text(f"Written {created} on {_machine()}. Each section names its input; numbers come from the "
             "files listed, produced on the machines they record (benchmarks and training on this project's "
             "2-core CPU machine unless stated)."),
        Table(("input", "path", "present"), tuple(
            (name, str(path) if path is not None else "--", "yes" if path is not None and Path(path).exists() else "no")
            for name, path in (("results", inputs.results), ("robustness", inputs.robustness),
                               ("benchmarks", inputs.benchmarks), ("checkpoints", inputs.checkpoints),
                               ("demo evaluation", inputs.demo)))),
    ])
    with tempfile.TemporaryDirectory(prefix="skillformer-report-") as scratch:
        sections = [
            about,
            results_section(inputs.results),
            progress_section(inputs.results, inputs.demo, inputs.plots_per_task, Path(scratch)),
            demo_section(inputs.demo),
            robustness_section(inputs.robustness),
            benchmarks_section(inputs.benchmarks),
            training_section(inputs.checkpoints),
        ]
    return Report(title, sections)


def write_report(report: Report, out_dir: str | Path) -> dict[str, Path]:
    """Write ``report.md`` (+ ``img/*.png``) and the self-contained ``report.html``; return their paths.

    Figures are written first and the two documents last, each atomically, so a reader never finds a
    document pointing at a missing image. Stale images from an earlier report are removed.
    """
    out = Path(out_dir)
    images = out / "img"
    names = [f.name for f in report.figures]
    if len(set(names)) != len(names):
        raise DatasetError(f"two report figures share a file name: {sorted(n for n in names if names.count(n) > 1)}")
    for figure in report.figures:
        _atomic_write_bytes(images / figure.name, figure.png)
    markdown = _atomic_write_bytes(out / "report.md", report.to_markdown("img").encode("utf-8"))
    page = _atomic_write_bytes(out / "report.html", report.to_html().encode("utf-8"))
    if images.is_dir():
        for stale in images.glob("*.png"):
            if stale.name not in names:
                stale.unlink(missing_ok=True)
    return {"markdown": markdown, "html": page, "images": images}
