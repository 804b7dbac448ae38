# Ablation "SkillFormer (K=1)" on blind cube search: one event slot instead of three. The memory size
# is min(task K, model.memory_slots), so capping the model's slots at 1 gives K=1 (stored in the
# checkpoint; evaluate with memory_capacity = the checkpoint's metadata.memory_capacity).
base: cpu_blind_cube_search.yaml
model: {memory_slots: 1}
