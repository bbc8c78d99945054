# Points sampled on a mesh's surface (with normals); the mesh is the ground truth.
# Any .ply, .obj, .stl, .vtk mesh:  dataset=mesh dataset.path=/path/to/model.obj
# or a procedural one (sdfrecon/data/procedural.py): dataset.path=procedural:hex_nut|plane|rods
defaults:
  - base_mesh   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.path}}
kind: mesh
path: ../shared/data/cow.obj
n_points: 5000        # training points
n_held_out: 5000      # evaluation points, sampled independently
use_normals: true
up: [0.0, 1.0, 0.0]     # the up axis of pictures (the bunny and the cow are y-up)
