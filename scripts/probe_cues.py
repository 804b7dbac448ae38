"""Which modality can see each cue the synthetic tasks plant? Linear probes of frozen features (docs/cue_probes.md).

For each cue of :data:`skillformer_core.training.cue_probes.CUES`, label ticks of the training episodes
(``<train-root>/<task>``, split "train") and the held-out episodes (``<test-root>/<task>``, split "test")
from their annotation, read the frozen features of the task's SkillFormer checkpoint (its RGB encoder,
its pretrained tactile encoder with background subtraction), fit a logistic probe per view and print
held-out accuracy beside chance:

    OMP_NUM_THREADS=1 nice -n 19 .venv/bin/python scripts/probe_cues.py --cv-folds 5 \\
        --json artifacts/cue_probes/report.json
    # the strongest learner: the model's conv encoder trained from scratch per cue and view
    OMP_NUM_THREADS=1 nice -n 19 .venv/bin/python scripts/probe_cues.py --learner conv \\
        --json artifacts/cue_probes/report_conv.json

One process, one thread. Features are cached under ``--cache`` (keyed by encoder weights and episode).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from skillformer_core.recordings.dataset import open_dataset  # noqa: E402
from skillformer_core.training.cue_probes import (  # noqa: E402
    CONV_VIEWS,
    CUES,
    VIEWS,
    ConvProbeConfig,
    markdown_table,
    run_cue_probes,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cues", nargs="+", default=list(CUES), choices=list(CUES), metavar="CUE",
                        help=f"cues to probe (default: all of {', '.join(CUES)})")
    parser.add_argument("--views", nargs="+", default=list(VIEWS), choices=list(VIEWS), metavar="VIEW",
                        help="feature views (default: all); quote names with spaces")
    parser.add_argument("--train-root", type=Path, default=Path("data/export"))
    parser.add_argument("--test-root", type=Path, default=Path("data/export_test"))
    parser.add_argument("--checkpoint", default="checkpoints/cpu_{task}",
                        help="SkillFormer checkpoint per task ({task} is replaced; default %(default)s)")
    parser.add_argument("--cache", type=Path, default=Path("artifacts/cue_probes/features"))
    parser.add_argument("--cv-folds", type=int, default=0,
                        help="also score by grouped k-fold cross-validation over the training episodes (0: off)")
    parser.add_argument("--learner", choices=("logistic", "conv"), default="logistic",
                        help="logistic: linear probes of frozen features and pixels (default); conv: the model's "
                        f"encoder architecture trained from scratch per cue, views {', '.join(CONV_VIEWS)}")
    parser.add_argument("--conv-steps", type=int, default=ConvProbeConfig.steps)
    parser.add_argument("--conv-batch", type=int, default=ConvProbeConfig.batch_size)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None, help="write the report here too")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    tasks = sorted({CUES[c].task for c in args.cues})
    train = {t: open_dataset(args.train_root / t, split="train") for t in tasks}
    test = {t: open_dataset(args.test_root / t, split="test") for t in tasks}
    checkpoints = {t: args.checkpoint.format(task=t) for t in tasks}
    started = time.perf_counter()
    conv = ConvProbeConfig(steps=args.conv_steps, batch_size=args.conv_batch) if args.learner == "conv" else None
    views = [v for v in args.views if v in CONV_VIEWS] if conv is not None else args.views
    report = run_cue_probes(args.cues, train, test, checkpoints, args.cache, args.cv_folds, views, args.seed, conv,
                            log=lambda line: print(line, file=sys.stderr, flush=True))
    report["seconds"] = round(time.perf_counter() - started, 1)
    report["command"] = " ".join(["scripts/probe_cues.py", *(argv if argv is not None else sys.argv[1:])])
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    print(markdown_table(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
