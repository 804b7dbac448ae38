"""``skillformer-bag export-onnx``: build a checkpoint's ONNX graphs for the onnxruntime engine ahead of time.

::

    skillformer-bag export-onnx checkpoints/cpu_lamp_replacement
    skillformer-bag export-onnx /opt/models/lamp --cache-dir ~/.cache/skillformer/onnx --task lamp_replacement

The inference node and ``skillformer-bag eval`` export these graphs on first load anyway; exporting them
here moves that cost (a few seconds) off the robot's start-up, and lets a checkpoint directory that will
be read-only later ship with its graphs. The graphs go to ``<checkpoint>/onnx/<hash>/`` (or
``--cache-dir``), keyed by the SHA-256 of the checkpoint's config.json and model.safetensors: the frame
encoders, and the fusion of all skills of each task (the checkpoint's own task unless ``--task`` names
others). Graphs already there and matching the checkpoint are reused; a stale or corrupted one is
exported again. Each freshly exported graph is checked against torch before it is kept.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser("export-onnx", help="export a checkpoint's ONNX graphs for engine: onnxruntime",
                              description=__doc__.splitlines()[0].replace("``", ""))
    p.add_argument("checkpoint", type=Path, help="checkpoint directory")
    p.add_argument("--cache-dir", type=Path, default=None, metavar="DIR",
                   help="where the graphs go (default: <checkpoint>/onnx), as the node's onnx_cache_dir")
    p.add_argument("--task", nargs="+", default=None, metavar="NAME_OR_YAML",
                   help="tasks whose fusion graphs to build (default: the task the checkpoint was trained on)")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from skillformer_core.engine.onnxruntime_engine import OnnxRuntimeEngine
    from skillformer_core.model import load_checkpoint
    from skillformer_core.estimator.online import OnlineEstimator
    from skillformer_core.live.runtime import task_for

    loaded = load_checkpoint(args.checkpoint)
    engine = OnnxRuntimeEngine.for_checkpoint(args.checkpoint, loaded.model, args.cache_dir)
    for name in args.task or [""]:
        task = task_for(loaded, name)
        # The estimator asks the engine for the fusion graph of this task's S and K, as the node does.
        OnlineEstimator(loaded.model, task, loaded.embeddings_for(task), engine=engine)
    for record in engine.records:
        state = f"exported ({record.reason})" if record.exported else "reused"
        print(f"{record.path}: {state}")
    return 0
