# The CPU recipe in one run, for a task of one's own (`skillformer-train --init-config` starts from it;
# not a run config by itself: it names no task). The same model as the shipped cpu_<task>.yaml, but
# instead of a separate RGB stage the RGB conv encoder trains end to end in the first 12 epochs (the
# warm-up without memory; touch from the frozen pretrained tactile encoder), then it is frozen and the
# 20 stage-2 epochs (self-selected event memory) train from cached features (`encoder_epochs`).
base: _base_cpu.yaml
model:
  rgb_encoder: {freeze: false}
stage1_epochs: 12
encoder_epochs: 12
stage2_epochs: 20
