# Bottle capping (paper, appendix A.1.2). Slide cap ends with a brief slip seen in touch.
name: bottle_capping
description: pick up the cap and put it on the bottle
memory_slots: 1
# The tracker ends a skill when its own progress reaches its threshold (the paper's rule), confirmed below.
# The successor-evidence and plateau recoveries (lamp's settings) were chosen for bottle's earlier models
# (4-tick RGB window), whose continuous skills plateaued under 0.95; with the 24-tick window they do not
# help: on 20 training episodes, seeds 0 / 1, agreement 0.9253 / 0.9363 with the paper's rule against
# 0.9256 / 0.9328 with both (successor evidence never fired); held-out 0.892 / 0.908 against 0.883 / 0.899
# (docs/journal.md, 2026-12-24).
# "align cap" is discrete and its prediction crosses 0.25 several ticks before it ends, so the tracker left
# it early (median 4.5-7 ticks on the validation episodes). As on blind search, the window enters the
# memory at the event (0.25, as the models were trained) but the tracker moves on -- and announces the
# event -- once the progress reaches 0.8, or 5 ticks later. On the 24 validation episodes, seeds 0 / 1:
# agreement 0.895 / 0.903 -> 0.905 / 0.908 ("align cap" tracked on 0.52 / 0.69 -> 0.63 / 0.77 of its
# ticks), tracker MSE 9.23 / 9.57 -> 9.22 / 9.58 x 10^-3; 0.6, 0.9, 3, 8 or 10 ticks within 0.002 of it
# (docs/journal.md, 2026-12-25 midday).
confirm_level: 0.8
confirm_ticks: 5
start: reach bottle cap
skills:
  - {name: reach bottle cap, progress_type: continuous, next: grasp cap}
  - {name: grasp cap, progress_type: continuous, next: reach bottle}
  - {name: reach bottle, progress_type: continuous, next: align cap}
  - {name: align cap, progress_type: discrete, next: slide cap}
  - {name: slide cap, progress_type: discrete}
