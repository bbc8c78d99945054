# One camera at `eye` looking at `target`.
defaults:
  - base_look_at   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

kind: look_at
eye: [3.0, 0.0, 1.5]
target: ${scene.view.target}
up: ${scene.view.up}
width: ${scene.view.width}
height: ${scene.view.height}
fov_deg: ${scene.view.fov_deg}
focal: null
