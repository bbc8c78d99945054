# Cameras on a ring around the scene; defaults come from the scene's `view` block.
defaults:
  - base_orbit   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

kind: orbit
n_views: ${scene.view.n_views}
radius: ${scene.view.radius}
elevation_deg: ${scene.view.elevation_deg}
up: ${scene.view.up}
target: ${scene.view.target}
start_azimuth_deg: 0.0
width: ${scene.view.width}
height: ${scene.view.height}
fov_deg: ${scene.view.fov_deg}   # horizontal field of view ...
focal: null                      # ... or a focal length in pixels, which wins when set
