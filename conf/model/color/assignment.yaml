# The reference writeup's colour network: embedding 3→39 (6 frequencies), Linear 39→128 + ReLU,
# four Linear 128→128 + ReLU, Linear 128→3 + Sigmoid. Position only.
defaults:
  - base_color   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: assignment
n_frequencies: 6
hidden: 128
n_layers: 5
n_features: 0          # SDF-network features fed in (0: none)
use_normals: false     # the SDF normal as an input (needs a double backward per sample)
use_view_dirs: false
view_frequencies: 4
plane_resolution: 0    # no triplane
plane_channels: 4
plane_init_std: 0.01
