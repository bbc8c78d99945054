# Multi-resolution hash encoding (Instant-NGP, pure PyTorch: sdfrecon/models/hash_grid_sdf.py) + a
# small ReLU MLP; starts as the SDF of a sphere. Optional: on this 2-core CPU the dense grids
# (model/sdf=grid) win at equal time (make bench-volsdf, the hashgrid setting; BENCHMARKS.md).
defaults:
  - base_hashgrid   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: hashgrid
n_levels: 16                 # resolutions from base_resolution to max_resolution, geometric steps
n_features_per_level: 2
log2_table_size: 19          # rows per level's table; coarse levels that fit are indexed directly
base_resolution: 16          # vertices per axis over the network's [-1, 1]^3
max_resolution: 512
hidden: 64
n_layers: 2
init_radius: 0.5
init_std: 1.0e-4             # tables start near zero (uniform ±init_std), as in Instant-NGP
lr_factor: 10.0              # the tables' learning rate is this times task.train.lr
