# SkillFormer on bottle_capping, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_bottle_capping_rgb.yaml   # the RGB stage (once per task)
#   skillformer-train --config config/train/cpu_bottle_capping.yaml
# Data: data/export/bottle_capping (skillformer-bag export); run: artifacts/runs/cpu_bottle_capping.
base: _base_cpu.yaml
task: bottle_capping
init_from: artifacts/runs/cpu_bottle_capping_rgb/model
