"""Cue probes: which modality can see each cue that the synthetic tasks plant (issue 18, item 6).

The benchmark is meant to be a controlled experiment: every skill termination is made observable in
one modality only (:mod:`skillformer_core.synth.scripts`). This package checks that claim on the exported
data, with nothing of SkillFormer in the way. For each cue it labels ticks from the stored annotation,
reads the frozen features the model itself gets for those ticks, fits a linear (logistic) probe on the
training episodes and scores it on held-out episodes.

Modules: :mod:`.labels` (labelled ticks from an annotation), :mod:`.cues` (the cues and their labels),
:mod:`.views` (the features of a tick per view), :mod:`.probes` (the logistic and conv probes and their
scores), :mod:`.report` (a whole run and its table).
"""

from __future__ import annotations

from .cues import CUES, CueSamples, CueSpec, cue_samples
from .labels import (
    CueLabels,
    generator_facts,
    instance_ticks,
    outcome_labels,
    same_phase_windows,
    skill_end_labels,
    skill_instances,
    which_box_labels,
)
from .probes import CONV_VIEWS, ConvProbe, ConvProbeConfig, ProbeRow, bootstrap_interval, conv_probe, probe_view
from .report import markdown_table, run_cue_probes
from .views import PIXEL_SIZE, VIEWS, ModalityFeatures, frozen_modalities, view_features

__all__ = [
    "CueLabels",
    "CueSpec",
    "CUES",
    "CueSamples",
    "VIEWS",
    "PIXEL_SIZE",
    "ModalityFeatures",
    "ProbeRow",
    "instance_ticks",
    "skill_instances",
    "skill_end_labels",
    "outcome_labels",
    "which_box_labels",
    "same_phase_windows",
    "generator_facts",
    "cue_samples",
    "view_features",
    "bootstrap_interval",
    "probe_view",
    "CONV_VIEWS",
    "ConvProbeConfig",
    "ConvProbe",
    "conv_probe",
    "frozen_modalities",
    "run_cue_probes",
    "markdown_table",
]
