# The assignment's bunny point cloud (10000 points, y-up, no normals): train on [::2], hold out [1::2].
defaults:
  - base_bunny   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: bunny
kind: bunny
path: ../shared/data/bunny_pointcloud.npz   # relative to the working directory or the project root
key: verts
split: alternate
columns: null
sensor: null
up: [0.0, 1.0, 0.0]     # the up axis of pictures (the bunny and the cow are y-up)
