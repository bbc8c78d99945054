# Sphere-trace the scene from every camera: a PNG per view and a turntable GIF.
defaults:
  - base_render   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: render
subject: ${scene.name}   # names the run directory: runs/render/<scene>/...
save_views: true      # write views/rgb_NNN.png (and depth_NNN.png)
save_depth: true
gif: true             # write turntable.gif over all views
fps: 12
