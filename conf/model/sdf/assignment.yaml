# The reference writeup's SDF network: embedding 3→39 (6 frequencies), Linear 39→128 + ReLU,
# four Linear 128→128 + ReLU, Linear 128→1.
defaults:
  - base_mlp   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: assignment
n_frequencies: 6
hidden: 128
n_layers: 5
activation: relu
init: default
skips: []
