# SkillFormer on bottle_capping, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_bottle_capping_rgb.yaml   # the RGB stage (once per task)
#   skillformer-train --config config/train/cpu_bottle_capping.yaml
# Data: data/export/bottle_capping (skillformer-bag export); run: artifacts/runs/cpu_bottle_capping.
base: _base_cpu.yaml
task: bottle_capping
init_from: artifacts/runs/cpu_bottle_capping_rgb/model
# RGB window 4 frames 8 ticks apart (t ... t-24; the CPU base: 2 frames 4 apart), as blind search: seeds 0 / 1,
# annotated 11.9 / 9.9 -> 9.9 / 9.8, tracker 11.1 / 9.8 -> 9.8 / 8.4, Delay@0.9 7.98 / 8.05 -> 6.40 / 7.52,
# agreement 0.887 / 0.888 -> 0.883 / 0.899 (held-out; docs/journal.md, 2026-12-24).
model: {rgb_horizon: 4, rgb_stride: 8}
