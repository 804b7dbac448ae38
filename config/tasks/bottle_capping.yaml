# Bottle capping (paper, appendix A.1.2). Slide cap ends with a brief slip seen in touch.
name: bottle_capping
description: pick up the cap and put it on the bottle
memory_slots: 1
# The tracker follows the paper's rule only: a skill ends when its own progress reaches its threshold.
# The successor-evidence and plateau recoveries (lamp's settings) were chosen for bottle's earlier models
# (4-tick RGB window), whose continuous skills plateaued under 0.95; with the 24-tick window they do not
# help: on 20 training episodes, seeds 0 / 1, agreement 0.9253 / 0.9363 with the paper's rule against
# 0.9256 / 0.9328 with both (successor evidence never fired); held-out 0.892 / 0.908 against 0.883 / 0.899
# (docs/journal.md, 2026-12-24).
start: reach bottle cap
skills:
  - {name: reach bottle cap, progress_type: continuous, next: grasp cap}
  - {name: grasp cap, progress_type: continuous, next: reach bottle}
  - {name: reach bottle, progress_type: continuous, next: align cap}
  - {name: align cap, progress_type: discrete, next: slide cap}
  - {name: slide cap, progress_type: discrete}
