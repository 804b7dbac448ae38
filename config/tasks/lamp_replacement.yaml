# Lamp replacement (paper, appendix A.1.1). The light-on cue is disabled, so twist completion is tactile.
name: lamp_replacement
description: pick up the bulb and screw it into the lamp socket
memory_slots: 1
# The deployed tracker also ends a continuous active skill whose progress has stood still for 10 ticks at
# >= 0.75 (within 0.04): the continuous skills' predictions reach 0.95 late or plateau under it when their
# event is not yet in memory; and a discrete skill entered with its prediction already past its threshold
# must first fall below it (or stay active 10 ticks): "align bulb" can stand at 1 on the tick "reach lamp
# socket" ends early. Chosen on 20 training episodes per seed with the 24-tick-window models: against
# the previous settings (successor evidence 0.3 / 5 ticks, plateau 6 ticks, no guard) agreement 0.896 /
# 0.746 -> 0.916 / 0.764 and tracker-mode MSE 9.43 / 9.48 -> 8.37 / 9.37 x 10^-3 (seeds 0 / 1;
# docs/journal.md, 2026-12-24 afternoon). Training's event selection is unaffected.
plateau_level: 0.75
plateau_ticks: 10
plateau_tolerance: 0.04
entry_guard_ticks: 10
start: reach bulb
skills:
  - {name: reach bulb, progress_type: continuous, next: grasp bulb}
  - {name: grasp bulb, progress_type: continuous, next: reach lamp socket}
  - {name: reach lamp socket, progress_type: continuous, next: align bulb}
  - {name: align bulb, progress_type: discrete, next: twist bulb}
# "twist bulb" ends at |p| >= 0.4 instead of the paper's 0.25 for discrete skills: the models' twist
# prediction rises to 0.3-0.5 at the end of every stroke, so at 0.25 the tracker ended the task a few ticks
# early in most episodes and after an earlier stroke in some; stage 2 selected the twist's memory window at
# 0.45 (config/train/cpu_lamp_replacement.yaml), so 0.25 was never what the models trained with. Chosen on
# the 24 validation episodes, 4-layer models, seeds 0 / 1 / 2: agreement 0.877 / 0.887 / 0.824 -> 0.904 /
# 0.912 / 0.849, tracker MSE 8.31 / 8.40 / 13.60 -> 7.89 / 7.70 / 13.13, annotated 8.10 / 8.93 / 13.74 ->
# 7.38 / 8.26 / 13.14 x 10^-3, Delay@0.9 6.60 / 6.56 / 9.20 -> 6.37 / 6.28 / 7.76; 0.35 less good, 0.45 /
# 0.5 worse on seed 0 (tracker 10.1 / 10.1: a twist that peaks under the threshold never ends)
# (docs/journal.md, 2026-12-24 late).
  - {name: twist bulb, progress_type: discrete, event_threshold: 0.4}
