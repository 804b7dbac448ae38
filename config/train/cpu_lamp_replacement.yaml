# SkillFormer on lamp_replacement, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_lamp_replacement_rgb.yaml   # the RGB stage (once per task)
#   skillformer-train --config config/train/cpu_lamp_replacement.yaml
# Data: data/export/lamp_replacement (skillformer-bag export); run: artifacts/runs/cpu_lamp_replacement.
base: _base_cpu.yaml
task: lamp_replacement
init_from: artifacts/runs/cpu_lamp_replacement_rgb/model
# 40 stage-2 epochs (the CPU base has 20): lamp's held-out error keeps falling past 20 epochs for every
# method, bottle's does not (docs/journal.md, 2026-12-18). The lamp ablations inherit it.
stage2_epochs: 40
