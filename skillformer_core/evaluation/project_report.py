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
is a small document model (:class:`Text`, :class:`Table`, :class:`Figure` blocks in :class:`Section`\\ s,
:mod:`.project_report_document`) rendered twice: ``report.md`` (figures copied next to it under ``img/``)
and ``report.html`` (figures embedded as base64 PNG, no external file, script or stylesheet). Both are
written atomically.

Where the inputs live is a :class:`ReportInputs` (:mod:`.project_report_inputs`); the sections are built
in :mod:`.project_report_sections` and :mod:`.project_report_benchmarks`. Their public names are
importable from here too.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import sys
import tempfile
from pathlib import Path

from .. import __version__
from ..errors import ConfigError, DatasetError
from ..fsutil import atomic_write_bytes as _atomic_write_bytes
from .project_report_benchmarks import benchmarks_section
from .project_report_document import Block, Figure, Report, Section, Table, Text
from .project_report_inputs import NOT_RUN, ReportInputs
from .project_report_sections import (
    demo_section,
    progress_section,
    results_section,
    robustness_section,
    training_section,
)

__all__ = [
    "Text",
    "Table",
    "Figure",
    "Block",
    "Section",
    "Report",
    "ReportInputs",
    "build_report",
    "write_report",
    "NOT_RUN",
]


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
