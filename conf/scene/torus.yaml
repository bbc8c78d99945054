# The reference writeup's torus: ring in the xy-plane, R = 1.0, r = 0.25, at the origin.
defaults:
  - base_scene   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: torus
bounds: null          # computed from the primitives (radius R + r)
objects:
  - type: torus
    center: [0.0, 0.0, 0.0]
    R: 1.0
    r: 0.25
    color: [0.85, 0.45, 0.2]
# default views: a ring of radius 3 around the origin, z up
view:
  width: 256
  height: 256
  fov_deg: 60.0
  radius: 3.0
  elevation_deg: 30.0
  up: z
  target: [0.0, 0.0, 0.0]
  n_views: 36
