"""Cue probes: which modality can see each cue that the synthetic tasks plant.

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

# The package exports what each module exports (its ``__all__``).
from . import cues, labels, probes, report, views
from .cues import *
from .labels import *
from .probes import *
from .report import *
from .views import *

__all__ = [*labels.__all__, *cues.__all__, *views.__all__, *probes.__all__, *report.__all__]
