# Shared settings of the ReWiND baseline on CPU (not a run config by itself: it names no task).
# ReWiND (paper appendix): a causal transformer over frozen per-frame image features and the skill
# text, per-frame sigmoid progress, clips of <= 16 frames, 80% rewound clips, 20% mismatched negatives,
# lr 1e-4 decaying to 1e-5 after a warm-up. CPU: frozen ImageNet EfficientNet-Lite0 features (cached
# once per run under <out>/features/) instead of DINOv2, the packaged MiniLM-L6 instead of MiniLM-L12,
# d=128; the paper's 20k steps x batch 256 are scaled to the CPU budget (warm-up scaled alike).
model:
  kind: rewind
  image_encoder: {kind: efficientnet_lite0, freeze: true}
  text: {kind: minilm}
  text_dim: 384
  d_model: 128
  n_heads: 4
  n_layers: 4
  ff_mult: 4
  dropout: 0.1
  max_frames: 16
conditional_targets: ramp   # as the SkillFormer configs (_base_cpu.yaml): the same training targets
rewind:
  clip_frames: 16
  frame_stride: 4
  mismatch_prob: 0.2
  rewind_prob: 0.8
  feature_batch: 64
batch_size: 64
stage1_epochs: 20   # ReWiND has no event memory: the two stage counts only add up to the epochs
stage2_epochs: 0
samples_per_epoch: 6400
lr: 1.0e-4
encoder_lr: 1.0e-4  # unused: the image encoder is frozen
weight_decay: 0.01
grad_clip: 1.0
schedule: cosine
warmup_steps: 100
min_lr_ratio: 0.1
seed: 0
# One intra-op thread: on an idle 2-core machine two threads are ~1.35x faster, but when anything else
# runs (these machines are shared) two threads made steps 2-20x slower (bf16 conv backward with a
# contended second core); one thread is never worse than ~1.4x. Set 2 on a dedicated machine.
num_threads: 1
device: auto
precision: fp32
checkpoint_every: 500
keep_checkpoints: 2
log_every: 20
progress_bar: true
eval: {every_epochs: 0, split: test, max_episodes: 0}
