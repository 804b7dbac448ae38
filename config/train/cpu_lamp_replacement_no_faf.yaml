# Ablation "w/o FAF": a generic ImageNet encoder for touch instead of a tactile-pretrained one. The
# paper swaps FAF for an ImageNet DINOv2; on CPU the tactile conv encoder (trained from scratch, the
# CPU stand-in for FAF) is swapped for the frozen ImageNet EfficientNet-Lite0 whose weights ship on
# PyPI, at the export resolution. Frozen, its per-frame features are computed once and cached.
base: cpu_lamp_replacement.yaml
model:
  tactile_encoder: {kind: efficientnet_lite0, image_size: [64, 48], freeze: true, background_subtraction: false,
                    init_weights: null, init_weights_sha256: null}
