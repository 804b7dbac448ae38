# SkillFormer on lamp_replacement, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_lamp_replacement.yaml
# Data: data/export/lamp_replacement (skillformer-bag export); run: artifacts/runs/cpu_lamp_replacement.
base: _base_cpu.yaml
task: lamp_replacement
# Three queries per sampled tick (the active skill at weight alpha, two inactive ones at (1-alpha)/2):
# the paper's expected loss with less variance; measured better on this task (config/train/README.md).
queries_per_tick: 3
