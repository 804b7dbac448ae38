# SkillFormer on blind_cube_search, CPU default (full model: RGB + dual tactile + event memory).
#   skillformer-train --config config/train/cpu_blind_cube_search_rgb.yaml   # the RGB stage (once per task)
#   skillformer-train --config config/train/cpu_blind_cube_search.yaml
# Data: data/export/blind_cube_search (skillformer-bag export); run: artifacts/runs/cpu_blind_cube_search.
base: _base_cpu.yaml
task: blind_cube_search
init_from: artifacts/runs/cpu_blind_cube_search_rgb/model
