"""The pretrained tactile encoder (issue 18 item 5): pretraining on the generic contact corpus
(:mod:`skillformer_core.synth.tactile_corpus`) and linear probes of its features.

Files: ``pretrain.py`` (the encoder + linear contact head, the training loop), ``probe.py`` (linear
probes: ridge regression and logistic classification on frozen features), ``task_frames.py`` (exported
task tactile frames labelled with the contact the synthetic script rendered). The command line is
``scripts/pretrain_tactile.py``; the report is docs/tactile_pretraining.md.
"""

from __future__ import annotations

from .pretrain import (
    DEFAULT_TACTILE_ENCODER,
    REGRESSION_TARGETS,
    ContactHead,
    PretrainConfig,
    PretrainResult,
    encode_corpus,
    pretrain_encoder,
    regression_targets,
)

__all__ = [
    "DEFAULT_TACTILE_ENCODER",
    "REGRESSION_TARGETS",
    "ContactHead",
    "PretrainConfig",
    "PretrainResult",
    "encode_corpus",
    "pretrain_encoder",
    "regression_targets",
]
