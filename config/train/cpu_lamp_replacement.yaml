# SkillFormer on lamp_replacement, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_lamp_replacement_rgb.yaml   # the RGB stage (once per task)
#   skillformer-train --config config/train/cpu_lamp_replacement.yaml
# Data: data/export/lamp_replacement (skillformer-bag export); run: artifacts/runs/cpu_lamp_replacement.
base: _base_cpu.yaml
task: lamp_replacement
init_from: artifacts/runs/cpu_lamp_replacement_rgb/model
# RGB window 4 frames 8 ticks apart (t, t-8, t-16, t-24; the CPU base: 2 frames 4 apart), as blind search
# and bottle. Seeds 0 / 1 at 60 epochs: annotated 10.0 / 10.8 -> 10.2 / 6.3, Delay@0.9 9.6 (mean) -> 6.10 /
# 8.05, tracker 10.4 / 6.5 (held-out; docs/journal.md, 2026-12-24). The RGB stage is unchanged.
model: {rgb_horizon: 4, rgb_stride: 8, n_layers: 4}
# A 4-layer fusion (the paper's depth; the CPU base has 2), chosen on the 24 validation episodes of `make
# valset` with seeds 0 / 1: annotated 9.38 / 9.81 -> 8.10 / 8.93, tracker 12.90 / 9.71 -> 8.31 / 8.40,
# Delay@0.9 7.62 / 7.90 -> 6.60 / 6.56 (3 layers, seed 0: 16.16, worse). Costs ~1.4 ms a tick with
# onnxruntime (the fusion of all skills 0.85 -> 2.26 ms) and ~18 min of training (docs/journal.md,
# 2026-12-24 night). The ablations inherit it.
# 60 stage-2 epochs (the CPU base has 20): lamp's held-out error keeps falling past 20 epochs for every
# method, bottle's does not (docs/journal.md, 2026-12-18); from 40 to 60 the full model's two seeds went
# from 10.1 / 15.3 to 10.0 / 10.8 annotated, twist bulb 38.0 / 60.8 to 38.9 / 39.6, its event within a few
# ticks of the end and held after it (docs/journal.md, 2026-12-24 morning). The ablations inherit it.
stage2_epochs: 60
# The end of the twist is a force trend over the last stroke's final 0.3-0.6 s, and its discrete target
# leaves 0 on the last 5 ticks only (~1% of a lamp episode): drawn uniformly, the model never learns to
# read it and fires only at the release, after the pause that follows the last stroke, where its event
# can no longer enter the memory. Drawing the discrete skills' terminal ticks 10x as often makes the
# event fire within the skill in most episodes (docs/journal.md, 2026-12-23 night). The ablations inherit it.
terminal_weight: 10
# Stage 2 selects "twist bulb"'s memory window at 0.45 instead of the task's threshold (training only; the
# node and every evaluation use the task file's, 0.4 since 2026-12-24, the paper's 0.25 before). The models' twist prediction rises to 0.3-0.5 at the end of every
# stroke, so at 0.25 a quarter to half of the twist windows they trained with came from an earlier stroke;
# at 0.45 they come from the last. On 20 training episodes per seed, deployed at 0.25: agreement 0.916 /
# 0.764 -> 0.949 / 0.920, tracker MSE 8.37 / 9.37 -> 2.43 / 4.89 x 10^-3 (docs/journal.md, 2026-12-24
# afternoon). The ablations with memory inherit it.
selection_thresholds: {twist bulb: 0.45}
