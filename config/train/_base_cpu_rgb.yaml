# The RGB stage of the CPU recipe (not a run config by itself: it names no task): a vision-only
# SkillFormer trained end to end without memory (the paper's warm-up), whose RGB encoder the task's
# full model and its ablations start from (`init_from`) and keep frozen. cpu_<task>_rgb.yaml inherit it.
base: _base_cpu.yaml
model:
  use_tactile: false
  rgb_encoder: {freeze: false}
stage1_epochs: 12
stage2_epochs: 0
# This stage has no memory, so no event to time: it trains on the exported targets, as its shipped
# runs did (the stage-2 runs use conditional_targets: ramp from _base_cpu.yaml).
conditional_targets: exported
