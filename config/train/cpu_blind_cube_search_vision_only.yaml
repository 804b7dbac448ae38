# Ablation "Vision Only": no tactile encoder or tokens; event memory kept with K=3, as in the paper.
base: cpu_blind_cube_search.yaml
model: {use_tactile: false}
