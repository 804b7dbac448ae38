# Lamp replacement (paper, appendix A.1.1). The light-on cue is disabled, so twist completion is tactile.
name: lamp_replacement
description: pick up the bulb and screw it into the lamp socket
memory_slots: 1
# The deployed tracker also ends the active skill once its successor has been under way for 5 ticks
# (a continuous successor's progress >= 0.3, a discrete one past its own threshold), or once a continuous
# active skill's progress has stood still for 6 ticks at >= 0.75 (within 0.04): the continuous skills'
# predictions reach 0.95 late or plateau under it when their event is not yet in memory. Both chosen on
# 20 training episodes of the previous lamp scene (docs/journal.md, 2026-12-23) and checked again on the
# current one (scene version 3, 60-epoch models): the alternatives move agreement by at most 0.01
# (docs/deployment.md). Training's event selection is unaffected.
successor_evidence: 0.3
successor_ticks: 5
plateau_level: 0.75
plateau_ticks: 6
plateau_tolerance: 0.04
start: reach bulb
skills:
  - {name: reach bulb, progress_type: continuous, next: grasp bulb}
  - {name: grasp bulb, progress_type: continuous, next: reach lamp socket}
  - {name: reach lamp socket, progress_type: continuous, next: align bulb}
  - {name: align bulb, progress_type: discrete, next: twist bulb}
  - {name: twist bulb, progress_type: discrete}
