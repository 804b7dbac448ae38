# Blind cube search over three boxes (paper, appendix A.1.3). Inspect box k is conditional:
# +1 the cube is found (go to the puzzle box), -1 a distractor (withdraw and try the next box).
name: blind_cube_search
description: find the cube hidden in one of three boxes and insert it into the puzzle box
memory_slots: 3
# The deployed tracker also ends an active continuous skill whose progress has stood still for 6 ticks at
# >= 0.75 (within 0.04): "withdraw box k" and "reach box k" plateau under the 0.95 threshold after their
# end, and without this rule the tracker held them into the next skill on half the ticks. The setting is
# lamp's; stage 2's tracker-mode memories (`stage2_events: mixed`) use it too, so the model
# trains on the memories this tracker builds (docs/journal.md, 2026-12-24).
plateau_level: 0.75
plateau_ticks: 6
plateau_tolerance: 0.04
# And it revises an inspection's outcome that the skill's own progress, read on in the skill that followed,
# contradicts at |p| >= 0.9 for 5 ticks: "inspect box 2" sits at -0.2..-0.4 before the box opens, so its
# event can fire on entry with the failure outcome and the tracker withdraws from the box that holds the
# cube, while the same prediction goes to +1 moments later. On 20 training episodes per seed the rule
# fires 3 / 0 / 0 times and raises agreement 0.812 -> 0.869 (seed 0; seeds 1 / 2 unchanged, 0.878 / 0.918)
# (docs/journal.md, 2026-12-24 afternoon).
revision_level: 0.9
revision_ticks: 5
# A conditional skill entered with its prediction already past its threshold must first fall below it (or
# stay active 10 ticks) before its own event may end it: "inspect box k" sits at -0.2..-0.4 on the tick
# "reach box k" ends, so its event fired on entry with the failure outcome, 10-16 ticks before the box
# opened, and the memory kept a window that shows no inspection. Chosen on the 24 validation episodes,
# seeds 0 / 1 / 2: agreement 0.863 / 0.874 / 0.881 -> 0.874 / 0.876 / 0.886, tracker MSE 20.00 / 15.89 /
# 9.54 -> 15.70 / 16.02 / 7.71 x 10^-3; 5 ticks less good on seed 0 (0.864), 15 the same within 0.002;
# the inspections' threshold at 0.35 / 0.4 or insert cube's at 0.85 / 0.9 on top not better on every seed
# (docs/journal.md, 2026-12-24 late).
entry_guard_ticks: 10
# An inspection's window enters the memory at its event (|progress| 0.25, as the models were trained),
# but the tracker moves on -- and announces the event -- once |progress| reaches 0.8, or 5 ticks later:
# its target ramps over the last 5 ticks of the skill, so 0.25 is crossed ~3 ticks before the box has been
# looked into, and the tracker left every inspection that early. The memory is the same; only the active
# skill and the published event follow later. Chosen on the 24 validation episodes with the 45-epoch
# models, seeds 0 / 1 / 2: agreement 0.887 / 0.890 / 0.896 -> 0.902 / 0.905 / 0.911, tracker MSE
# unchanged (21.03 / 13.81 / 5.29 -> 21.03 / 13.77 / 5.29 x 10^-3); 0.7 gave 0.899 / 0.902 / 0.910,
# 0.9 0.906 / 0.903 / 0.910 (docs/journal.md, 2026-12-25 morning).
confirm_level: 0.8
confirm_ticks: 5
start: reach box 1
skills:
  - {name: reach box 1, progress_type: continuous, next: inspect box 1}
  - {name: inspect box 1, progress_type: conditional, on_success: reach puzzle box, on_failure: withdraw box 1}
  - {name: withdraw box 1, progress_type: continuous, next: reach box 2}
  - {name: reach box 2, progress_type: continuous, next: inspect box 2}
  - {name: inspect box 2, progress_type: conditional, on_success: reach puzzle box, on_failure: withdraw box 2}
  - {name: withdraw box 2, progress_type: continuous, next: reach box 3}
  - {name: reach box 3, progress_type: continuous, next: inspect box 3}
  - {name: inspect box 3, progress_type: conditional, on_success: reach puzzle box}
  - {name: reach puzzle box, progress_type: continuous, next: insert cube}
  - {name: insert cube, progress_type: continuous}
