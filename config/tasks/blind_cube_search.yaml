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
