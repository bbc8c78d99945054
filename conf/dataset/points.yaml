# Raw points or a scan from a file: .npy / .npz (key `points` or `verts`, optional `normals`),
# .ply, .xyz/.txt/.pts text, .las/.laz, .e57 (sdfrecon/data/scan_io.py), with sensor origins where the file has
# them.  dataset=points dataset.path=/path/to/cloud.xyz
defaults:
  - base_points   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.path}}
kind: points
path: ???
key: null
split: alternate      # alternate: train [::2], hold out [1::2]; none: evaluate on the training points
columns: null         # text files: the column names, e.g. "x y z _ nx ny nz" (null: by the count: xyz, +normals, +sensor_xyz)
sensor: null          # one static scanner position [x, y, z] for every point (null: the file's own origins, if any)
up: [0.0, 1.0, 0.0]     # the up axis of pictures (the bunny and the cow are y-up)
