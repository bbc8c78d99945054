# Dense multi-resolution feature grids + a small ReLU MLP (sdfrecon/models/grid_sdf.py); starts as
# the SDF of a sphere. Fast on a CPU (make bench-volsdf): the project's default for task=fit_images.
defaults:
  - base_grid   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: grid
resolutions: [32, 64, 128]   # grid vertices per axis, one grid per level, over the network's [-1, 1]^3
channels: 4                  # features per level
hidden: 64
n_layers: 2
init_radius: 0.5
init_std: 0.01
level_steps: [0, 0, 400]     # coarse to fine: the training step from which each level is used (the
                             # 128³ grid is half a step's time on a CPU; early on it buys nothing)
lr_factor: 10.0              # the grids' learning rate is this times task.train.lr
