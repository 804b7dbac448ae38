# SkillFormer on lamp_replacement, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_lamp_replacement_rgb.yaml   # the RGB stage (once per task)
#   skillformer-train --config config/train/cpu_lamp_replacement.yaml
# Data: data/export/lamp_replacement (skillformer-bag export); run: artifacts/runs/cpu_lamp_replacement.
base: _base_cpu.yaml
task: lamp_replacement
init_from: artifacts/runs/cpu_lamp_replacement_rgb/model
