# Shared settings of the CPU training configs (not a run config by itself: it names no task).
# The cpu_<task>.yaml files inherit it with `base: _base_cpu.yaml`; see config/train/README.md.
#
# Model: the CPU default -- d=128, 4 heads, 2 layers (the paper: 4; 2 keeps the per-tick latency low on 2
# cores); RGB window 2 frames 4 ticks apart, tactile 6 frames 2 ticks apart per sensor (paper: H_rgb=2,
# H_tac=6); frozen MiniLM text embeddings of the skill names.
# Encoders: the tactile encoder is the shipped pretrained conv (gelsight_contact_conv_v1, FAF's role:
# pretrained on generic rendered contacts, background subtraction as FAF preprocesses), frozen. The RGB
# conv encoder is trained by the task's RGB stage (cpu_<task>_rgb.yaml: vision-only warm-up, end to end)
# and frozen here, so this run trains projections, fusion and head from cached features.
model:
  d_model: 128
  n_heads: 4
  n_layers: 2
  ff_mult: 4
  dropout: 0.1
  rgb_horizon: 2
  rgb_stride: 4
  tactile_horizon: 6
  tactile_stride: 2
  memory_slots: 3
  output_activation: clamp
  rgb_encoder: {kind: conv, image_size: [64, 48], channels: [16, 32, 64, 128], norm_groups: 8, freeze: true}
  tactile_encoder:
    kind: conv
    image_size: [64, 48]
    channels: [16, 32, 64, 128]
    norm_groups: 8
    background_subtraction: true
    init_weights: gelsight_contact_conv_v1
    init_weights_sha256: 44ab5175ac42d55a4f7bbcc0386102b61c667a7908942be0402ee7547fca3396
    freeze: true
  text: {kind: minilm}
  text_dim: 384

# Optimisation. The paper fine-tunes pretrained encoders at 1e-5 under a 1e-4 base rate; the CPU conv
# encoders start from scratch, so they use the base rate. The CPU budget (~15 min on 2 cores) allows a
# few thousand steps, hence a higher base rate with warm-up and cosine decay than the paper's 1e-4.
batch_size: 32
# Stage 1 (warm-up without memory) is the RGB stage's; this run is stage 2 from its weights:
# self-selected events from the first step, refreshed every R=4 epochs.
stage1_epochs: 0
stage2_epochs: 20
samples_per_epoch: 3072
lr: 5.0e-4
encoder_lr: 5.0e-4
weight_decay: 0.01
grad_clip: 1.0
schedule: cosine
warmup_steps: 50
min_lr_ratio: 0.05
alpha: 0.8
event_refresh_every: 4
queries_per_tick: 3
# Conditional skills (blind search's "inspect box k") train on a ramp to their outcome over the export's
# last ramp_frames ticks, like discrete skills, instead of the outcome on the terminal tick alone, so
# their event fires before the skill ends, while the window still holds the touch that decided it
# (evaluation scores the exported targets either way). No effect on tasks without conditional skills.
conditional_targets: ramp
memory_grad: false
seed: 0
# One intra-op thread: on an idle 2-core machine two threads are ~1.35x faster, but when anything else
# runs (these machines are shared) two threads made steps 2-20x slower (bf16 conv backward with a
# contended second core); one thread is never worse than ~1.4x. Set 2 on a dedicated machine.
num_threads: 1
device: auto
checkpoint_every: 100
keep_checkpoints: 2
log_every: 10
progress_bar: true
precision: auto
eval: {every_epochs: 0, split: test, max_episodes: 0}
