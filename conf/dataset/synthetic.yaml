# Multi-view images of the analytic scene (scene=torus|complex) rendered by the sphere tracer
# (Lambert shading under a fixed light, primitive colours, white background); the scene's exact
# SDF is the ground truth for Chamfer and F-score.
defaults:
  - base_synthetic   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${scene.name}
kind: synthetic
camera:                    # cameras spread over a band of the view sphere (cameras.sphere_poses)
  kind: sphere
  n_views: 50
  radius: ${scene.view.radius}
  min_elevation_deg: -20.0
  max_elevation_deg: 75.0
  up: ${scene.view.up}
  target: ${scene.view.target}
  width: 64
  height: 64
  fov_deg: ${scene.view.fov_deg}
  focal: null
light_dir: [0.4, 0.3, 1.0]
ambient: 0.3
background: [1.0, 1.0, 1.0]
environment: null          # null: the constant background; sky: a textured environment at infinity
                           # (a smooth pattern of the ray direction, the same from every view)
use_masks: true            # false: drop the tracer's hit masks (an unmasked capture)
bound: views               # the bounding sphere from what a capture has: views (the training masks' visual
                             # hull, or without masks the sphere all cameras see); truth (the rendered
                             # scene's own extent: help no capture has)
bound_margin: 1.15         # the bounding sphere, widened by this, bounds the rays
supersample: 1             # k: k×k rays a pixel, averaged (anti-aliased edges, soft masks); 1: one ray a pixel
n_views: all               # training views: all, or a count
eval_views: 5              # a count spread evenly over the views, or a list of indices
view_seed: 0
n_gt_points: 20000         # ground-truth surface samples for Chamfer / F-score
gt_mesh: null              # a mesh (file or procedural:<name>) to score against instead of the scene's SDF
up: [0.0, 0.0, 1.0]
plain_background: auto     # no masks: take them from a background of one colour where the views' borders show one; true / false
