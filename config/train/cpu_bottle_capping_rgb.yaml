# The RGB stage for bottle_capping: trains the RGB conv encoder (vision only, no memory), 12 epochs.
#   skillformer-train --config config/train/cpu_bottle_capping_rgb.yaml    (before cpu_bottle_capping.yaml)
base: _base_cpu_rgb.yaml
task: bottle_capping
