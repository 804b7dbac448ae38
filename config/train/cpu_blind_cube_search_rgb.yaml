# The RGB stage for blind_cube_search: trains the RGB conv encoder (vision only, no memory), 12 epochs.
#   skillformer-train --config config/train/cpu_blind_cube_search_rgb.yaml    (before cpu_blind_cube_search.yaml)
base: _base_cpu_rgb.yaml
task: blind_cube_search
