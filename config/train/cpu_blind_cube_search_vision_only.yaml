# Ablation "Vision Only": no tactile encoder or tokens; event memory kept with K=3, as in the paper.
base: cpu_blind_cube_search.yaml
# The shipped checkpoints of this ablation (seeds 0 / 1) were trained before the full model's event tags
# (`memory_event_tags`); until they are retrained with them, the file says how they were trained.
model: {use_tactile: false, memory_event_tags: false}
