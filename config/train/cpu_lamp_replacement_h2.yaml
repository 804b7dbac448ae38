# Ablation "SkillFormer (h=2)": both horizons two frames (H_rgb = H_tac = 2) at lamp's strides (RGB 8
# ticks, tactile 2); memory and touch kept.
base: cpu_lamp_replacement.yaml
model: {rgb_horizon: 2, tactile_horizon: 2}
