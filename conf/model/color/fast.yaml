# The project's colour network (make bench-volsdf): a small MLP on the SDF network's features,
# the point and the embedded view direction (IDR/VolSDF's rendering network, smaller).
defaults:
  - base_color   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: fast
n_frequencies: 0       # the point itself (3); the SDF features carry the detail
hidden: 64
n_layers: 2
n_features: 32         # the SDF network grows a 32-wide feature head for this
use_normals: false
use_view_dirs: true
view_frequencies: 4
