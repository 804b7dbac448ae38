# SkillFormer on blind_cube_search, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_blind_cube_search_rgb.yaml   # the RGB stage (once per task)
#   skillformer-train --config config/train/cpu_blind_cube_search.yaml
# Data: data/export/blind_cube_search (skillformer-bag export); run: artifacts/runs/cpu_blind_cube_search.
base: _base_cpu.yaml
task: blind_cube_search
init_from: artifacts/runs/cpu_blind_cube_search_rgb/model
# Stage-2 memories: each episode's from the events under the annotated active skill (the paper's
# protocol) or from those the deployed tracker retains, drawn at every refresh. With the paper's rule
# only, the model reads the memories of the paper's protocol (annotated 63.2) but not the ones the node
# builds live, where late "withdraw box k" events leave other windows in memory (tracker 136.2); mixed:
# 71.7 / 84.1 (docs/journal.md, 2026-12-18). The tracker here is the task file's, with its plateau rule,
# so the model trains on the memories the node builds (docs/journal.md, 2026-12-24).
stage2_events: mixed
# RGB window 4 frames 8 ticks apart (t, t-8, t-16, t-24; the CPU base: 2 frames 4 apart). Blind search's
# skills are told apart by where the gripper is going, which one frame 4 ticks back barely shows. Seeds 0 / 1
# at 30 epochs: annotated 51.4 / 39.4 -> 8.5 / 10.6, tracker 64.8 / 39.0 -> 12.8 / 13.1, Delay@0.9
# 19.3 / 13.1 -> 9.0 / 8.2 (held-out; docs/journal.md, 2026-12-24). Two frames 24 apart gave 9.2 / 10.4
# (seed 0) with a later Delay (13.6). The RGB stage is unchanged: it trains the per-frame encoder.
model: {rgb_horizon: 4, rgb_stride: 8, memory_event_tags: true}
# Event tags (`model.memory_event_tags`, beyond the paper): each memory slot also carries an embedding of the
# event that retained it (the ended skill's text embedding, projected, and its outcome). With three slots
# and ten skills, the memory at "withdraw box 2" and at "reach box 3" holds windows the model had to tell
# apart by sight alone; with tags, seeds 0 / 1 on the 24 validation episodes: see docs/journal.md
# (2026-12-25, late morning).
# 45 stage-2 epochs (the CPU base has 20). From 30 to 45, on the 24 validation episodes, seeds 0 / 1 / 2:
# tracker agreement 0.874 / 0.876 / 0.886 -> 0.887 / 0.890 / 0.896, Delay@0.9 7.31 / 10.62 / 6.13 ->
# 5.17 / 7.92 / 5.28 (docs/journal.md, 2026-12-25); from 20 to 30 had helped too (2026-12-24).
# 24-25 min per model on the 2-core machine.
stage2_epochs: 45
