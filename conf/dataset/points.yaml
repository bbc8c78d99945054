# Raw points from a file: .npy / .npz (key `points` or `verts`, optional `normals`),
# .ply, or .xyz text (x y z [nx ny nz]).  dataset=points dataset.path=/path/to/cloud.xyz
defaults:
  - base_points   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.path}}
kind: points
path: ???
key: null
split: alternate      # alternate: train [::2], hold out [1::2]; none: evaluate on the training points
up: [0.0, 1.0, 0.0]     # the up axis of pictures (the bunny and the cow are y-up)
