# The RGB stage for lamp_replacement: trains the RGB conv encoder (vision only, no memory), 12 epochs.
#   skillformer-train --config config/train/cpu_lamp_replacement_rgb.yaml    (before cpu_lamp_replacement.yaml)
base: _base_cpu_rgb.yaml
task: lamp_replacement
