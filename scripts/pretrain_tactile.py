"""Pretrain the CPU tactile encoder on generic GelSight contacts, ship it, and probe it (docs/tactile_pretraining.md).

    # 1. corpus + pretraining (+ ship the weights under skillformer_core/model/weights/<name>.safetensors)
    nice -n 19 .venv/bin/python scripts/pretrain_tactile.py train --ship gelsight_contact_conv_v1
    # 2. linear probes: held-out corpora (other seeds, other sensors) and exported task frames
    nice -n 19 .venv/bin/python scripts/pretrain_tactile.py probe --weights gelsight_contact_conv_v1 \
        --sha256 <hex> --data data/export

Both run on one thread (torch and OpenCV), as the machine is shared. Corpora are cached as .npz under
``--out`` (``artifacts/tactile_pretraining`` by default) and regenerated when their config differs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from skillformer_core.errors import ConfigError  # noqa: E402
from skillformer_core.model.encoders import build_encoder  # noqa: E402
from skillformer_core.model.shipped_weights import conv_architecture, write_shipped_weights  # noqa: E402
from skillformer_core.synth.tactile_corpus import CORPUS_VERSION, CorpusConfig, TactileCorpus, generate_corpus  # noqa: E402
from skillformer_core.training.tactile_pretraining import (  # noqa: E402
    DEFAULT_TACTILE_ENCODER,
    PretrainConfig,
    encode_corpus,
    pretrain_encoder,
)
from skillformer_core.training.tactile_pretraining.probe import (  # noqa: E402
    corpus_probes,
    logistic_accuracy,
    pixel_features,
    task_probes,
)
from skillformer_core.training.tactile_pretraining.task_frames import (  # noqa: E402
    concat_task_frames,
    load_task_frames,
    render_task_frames,
)

#: Held-out probe corpora: seeds never used for pretraining (seed 0), so other sensors and indenter variants.
PROBE_FIT = CorpusConfig(seed=101, sensors=int(__import__("os").environ.get("PROBE_SENSORS", 24)), frames_per_sensor=128)
PROBE_TEST = CorpusConfig(seed=202, sensors=int(__import__("os").environ.get("PROBE_SENSORS", 24)), frames_per_sensor=128)
TASKS = ("lamp_replacement", "bottle_capping", "blind_cube_search")


def _corpus(config: CorpusConfig, out: Path) -> TactileCorpus:
    path = out / f"corpus_seed{config.seed}_{config.sensors}x{config.frames_per_sensor}.npz"
    if path.is_file():
        try:
            return TactileCorpus.load(path, expected=config)
        except ConfigError as exc:
            print(f"regenerating {path}: {exc}")
    start = time.perf_counter()
    corpus = generate_corpus(config)
    corpus.save(path)
    seconds = time.perf_counter() - start
    print(f"corpus seed {config.seed}: {len(corpus)} frames in {seconds:.0f} s ({1000 * seconds / len(corpus):.1f} ms "
          f"per frame) -> {path}")
    return corpus


def cmd_train(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = PretrainConfig(corpus=CorpusConfig(seed=0, sensors=args.sensors, frames_per_sensor=args.frames_per_sensor),
                            steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed)
    corpus = _corpus(config.corpus, out)
    result = pretrain_encoder(config, corpus, log=print)
    print(f"pretraining: {config.steps} steps of {config.batch_size} in {result.seconds:.0f} s")
    summary = {"config": config.to_dict(), "seconds": round(result.seconds, 1), "log": result.log}
    if args.ship:
        # Only what the run determines (no name, path or wall time): the same command writes the same bytes.
        final = {k: v for k, v in result.log[-1].items() if k != "seconds"}
        provenance = {"made_by": "scripts/pretrain_tactile.py train", "pretrain_config": config.to_dict(),
                      "corpus_version": CORPUS_VERSION, "final_losses": final, "torch": torch.__version__}
        path, sha = write_shipped_weights(result.encoder.state_dict(), args.ship, conv_architecture(config.encoder),
                                          provenance)
        summary["shipped"] = {"name": args.ship, "path": str(path), "sha256": sha, "bytes": path.stat().st_size}
        print(f"shipped {path} ({path.stat().st_size} bytes), sha256 {sha}")
    (out / "pretrain_summary.json").write_text(json.dumps(summary, indent=1))


def _table(rows: dict[str, dict[str, dict]], metrics: list[str]) -> str:
    """Markdown: one row per probe, one column per encoder (R^2 or accuracy), chance, test target std."""
    names = list(rows)
    lines = ["| probe | " + " | ".join(names) + " | chance | test target std |",
             "| --- |" + " --- |" * (len(names) + 2)]

    def cell(score: dict | None) -> str:
        return "–" if score is None else "n/a" if score["score"] != score["score"] else f"{score['score']:.3f}"

    for metric in metrics:
        scores = [rows[n].get(metric) for n in names]
        if all(s is None for s in scores):
            continue
        first = next(s for s in scores if s is not None)
        std = first.get("target_std", float("nan"))
        lines.append(f"| {metric} | " + " | ".join(cell(s) for s in scores) + f" | {first['chance']:.3f} | "
                     + ("" if std != std else f"{std:.3g}") + " |")
    return "\n".join(lines)


def cmd_probe(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pretrained_cfg = DEFAULT_TACTILE_ENCODER.__class__(**{**DEFAULT_TACTILE_ENCODER.to_dict(), "init_weights": args.weights,
                                                          "init_weights_sha256": args.sha256, "freeze": True})
    torch.manual_seed(0)
    encoders = {"pretrained": build_encoder(pretrained_cfg),
                "random init": build_encoder(DEFAULT_TACTILE_ENCODER.__class__(**{**DEFAULT_TACTILE_ENCODER.to_dict(),
                                                                                  "freeze": True}))}

    def features(name: str, frames: np.ndarray, backgrounds: np.ndarray) -> np.ndarray:
        if name == "pixels 16x12":  # background-subtracted frame, area-averaged: the no-encoder baseline
            return pixel_features(frames, backgrounds, (16, 12))
        return encode_corpus(encoders[name], frames, backgrounds)

    names = [*encoders, "pixels 16x12"]
    report: dict[str, dict] = {"corpus": {}, "tasks": {}}
    fit, test = _corpus(PROBE_FIT, out), _corpus(PROBE_TEST, out)
    for name in names:
        start = time.perf_counter()
        fx = features(name, fit.frames, fit.frame_backgrounds())
        tx = features(name, test.frames, test.frame_backgrounds())
        report["corpus"][name] = {k: vars(v) for k, v in corpus_probes(fx, fit, tx, test).items()}
        print(f"corpus probes, {name}: " + ", ".join(f"{k} {v['score']:.3f}" for k, v in report["corpus"][name].items())
              + f" ({time.perf_counter() - start:.0f} s)")
    sets = []
    task_features: dict[str, list[np.ndarray]] = {}
    for task in TASKS:
        root = Path(args.data) / task
        if (root / "index.json").is_file():
            frames = load_task_frames(root, max_episodes=args.max_episodes, tick_stride=args.tick_stride)
            source = f"exported, {root}"
            print(f"{task}: {len(frames.episodes)} exported episodes, {len(frames)} frames; exported frames "
                  f"reproduced byte for byte by the corpus chain: {frames.reproduced}/{frames.checked}")
        else:  # nothing exported here: the task generator's frames, rendered in memory through the same chain
            frames = render_task_frames(task, args.render_seed, args.render_episodes)
            source = f"rendered in memory, seed {args.render_seed}"
            print(f"{task}: no export at {root}; {len(frames.episodes)} episodes rendered in memory "
                  f"(seed {args.render_seed}), {len(frames)} frames")
        sets.append(frames)
        fit_eps = np.arange(0, len(frames.episodes), 2)  # even episodes fit, odd ones test
        report["tasks"][task] = {"episodes": len(frames.episodes), "frames": len(frames), "source": source,
                                 "reproduced": [frames.reproduced, frames.checked], "probes": {}}
        for name in names:
            x = features(name, frames.frames, frames.backgrounds)
            task_features.setdefault(name, []).append(x)
            report["tasks"][task]["probes"][name] = {k: vars(v) for k, v in task_probes(x, frames, fit_eps).items()}
            print(f"  {name}: " + ", ".join(f"{k} {v['score']:.3f}" for k, v in
                                            report["tasks"][task]["probes"][name].items()))
    if len(sets) > 1:
        pooled = concat_task_frames(sets)
        fit_eps = np.arange(0, len(pooled.episodes), 2)
        report["tasks"]["all tasks (shape)"] = {"episodes": len(pooled.episodes), "frames": len(pooled),
                                                "source": "the sets above", "probes": {}}
        fit = np.isin(pooled.episode, fit_eps) & pooled.contact
        test = ~np.isin(pooled.episode, fit_eps) & pooled.contact
        for name in names:
            x = np.concatenate(task_features[name])
            score = logistic_accuracy(x[fit], pooled.shape[fit], x[test], pooled.shape[test], groups=pooled.episode[fit])
            report["tasks"]["all tasks (shape)"]["probes"][name] = {"shape": vars(score)}
    (out / "probe_report.json").write_text(json.dumps(report, indent=1))
    lines = ["## Held-out corpus (fit: seed 101, test: seed 202)", "",
             _table(report["corpus"], ["contact", "force", "shear", "twist", "offset", "family", "slip", "slip_jump"])]
    for task, entry in report["tasks"].items():
        lines += ["", f"## {task} ({entry['episodes']} episodes, {entry['frames']} frames; {entry['source']})", "",
                  _table(entry["probes"], ["contact", "force", "shear", "twist", "offset", "shape"])]
    (out / "probe_report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="generate the corpus and pretrain (optionally ship the weights)")
    train.add_argument("--out", default="artifacts/tactile_pretraining")
    train.add_argument("--sensors", type=int, default=96)
    train.add_argument("--frames-per-sensor", type=int, default=256)
    train.add_argument("--steps", type=int, default=2400)
    train.add_argument("--batch-size", type=int, default=64)
    train.add_argument("--lr", type=float, default=2e-3)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--ship", metavar="NAME", help="write the encoder as shipped weights NAME")
    train.set_defaults(func=cmd_train)
    probe = sub.add_parser("probe", help="linear probes of the shipped weights against a random init")
    probe.add_argument("--weights", required=True, help="shipped weights name")
    probe.add_argument("--sha256", required=True)
    probe.add_argument("--out", default="artifacts/tactile_pretraining")
    probe.add_argument("--data", default="data/export", help="export roots <data>/<task> (read only)")
    probe.add_argument("--max-episodes", type=int, default=20)
    probe.add_argument("--tick-stride", type=int, default=2)
    probe.add_argument("--render-seed", type=int, default=9100,
                       help="seed of the task episodes rendered in memory for tasks without an export")
    probe.add_argument("--render-episodes", type=int, default=12)
    probe.set_defaults(func=cmd_probe)
    args = parser.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
