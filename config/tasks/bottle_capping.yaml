# Bottle capping (paper, appendix A.1.2). Slide cap ends with a brief slip seen in touch.
name: bottle_capping
description: pick up the cap and put it on the bottle
memory_slots: 1
# The deployed tracker also ends the active skill once its successor has been under way for 5 ticks
# (a continuous successor's progress >= 0.3, a discrete one past its own threshold), or once a continuous
# active skill's progress has stood still for 6 ticks at >= 0.75 (within 0.04): the continuous skills'
# predictions reach 0.95 late or plateau under it when their event is not yet in memory. Both chosen on
# 20 training episodes (docs/journal.md, 2026-12-23); training's event selection is unaffected.
successor_evidence: 0.3
successor_ticks: 5
plateau_level: 0.75
plateau_ticks: 6
plateau_tolerance: 0.04
start: reach bottle cap
skills:
  - {name: reach bottle cap, progress_type: continuous, next: grasp cap}
  - {name: grasp cap, progress_type: continuous, next: reach bottle}
  - {name: reach bottle, progress_type: continuous, next: align cap}
  - {name: align cap, progress_type: discrete, next: slide cap}
  - {name: slide cap, progress_type: discrete}
