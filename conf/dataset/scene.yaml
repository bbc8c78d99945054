# Points on an analytic scene's surface (scene=torus|complex), its exact SDF as ground truth.
defaults:
  - base_scene   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${scene.name}
kind: scene
n_points: 5000
n_held_out: 5000
use_normals: true
up: [0.0, 0.0, 1.0]
