# A NeRF-synthetic (Blender) scene: root/transforms_{train,val,test}.json + RGBA PNGs.
#   python -m sdfrecon task=fit_images dataset=nerf_synthetic dataset.root=/path/to/scene
defaults:
  - base_nerf_synthetic   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.root}}
kind: nerf_synthetic
root: ???                  # relative to the working directory or the project root
split: train               # the split trained on
size: 128                  # images resized to size×size (area averaging); null keeps the original
background: [1.0, 1.0, 1.0]  # alpha composited onto this
use_masks: true            # false: the alpha masks are dropped (the composited images alone; then plain_background decides)
eval_split: auto           # auto (transforms_test.json if present, else holdout), test, val, or holdout
holdout_every: 10          # eval_split=holdout or no test split: frames 0, k, 2k, ... of train are held out
bound_center: [0.0, 0.0, 0.0]
bound_radius: 1.5          # the Blender scenes fit in [-1.5, 1.5]^3
n_views: all               # training views: all, or a count chosen evenly among the non-eval views
eval_views: holdout        # holdout (the held-out frames), a count, or a list of view indices
view_seed: 0               # shifts which views a count picks (deterministically)
cache: true                # resized images cached under cache_dir, keyed by path, size, background
cache_dir: null            # null: ~/.cache/sdfrecon/multiview
up: [0.0, 0.0, 1.0]        # the up axis of turntables
plain_background: auto     # no masks: take them from a background of one colour where the views' borders show one; true / false
gt_mesh: null              # a ground-truth mesh (file or procedural:<name>) in the scene's world coordinates: Chamfer / F-score
n_gt_points: 50000         # samples on gt_mesh (area-weighted)
