# softplus(β=100) MLP with geometric initialisation (starts as the SDF of a sphere).
defaults:
  - base_mlp   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: geometric
n_frequencies: 0
hidden: 128
n_layers: 4               # 4×128 beat 5×128 at equal time (make bench-points)
activation: softplus
softplus_beta: 100.0
init: geometric
init_radius: 0.5
skips: []
residual_resolution: 0    # > 0: a grid of this many vertices per axis of signed-distance offsets added to the
                          # MLP, zero at the start (local capacity: sdfrecon/models/residual_grid.py; 0: none)
lr_factor: 1.0            # the offsets' learning rate is this times the task's (10 on a 128³ grid: specks everywhere)
