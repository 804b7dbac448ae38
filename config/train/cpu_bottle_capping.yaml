# SkillFormer on bottle_capping, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_bottle_capping.yaml
# Data: data/export/bottle_capping (skillformer-bag export); run: artifacts/runs/cpu_bottle_capping.
base: _base_cpu.yaml
task: bottle_capping
# Three queries per sampled tick (the active skill at weight alpha, two inactive ones at (1-alpha)/2):
# the paper's expected loss with less variance; measured better on this task (config/train/README.md).
queries_per_tick: 3
