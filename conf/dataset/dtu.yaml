# A DTU scene in the IDR / NeuS layout: root/image/*.png, root/mask/*.png (optional),
# root/cameras_sphere.npz (world_mat_i = K·[R|t], scale_mat_i: unit sphere → world).
#   python -m sdfrecon task=fit_images dataset=dtu dataset.root=/data/dtu/scan24
# Training happens inside the unit sphere of scale_mat; mesh.ply is written in the input's world.
defaults:
  - base_dtu   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.root}}
kind: dtu
root: ???                  # relative to the working directory or the project root
size: 200                  # views resized to this width in pixels (aspect kept; 1600×1200 → 200×150); null: original
background: [1.0, 1.0, 1.0]  # where masks exist (and use_masks), the image is composited onto this
use_masks: true            # use mask/ where present (masked DTU, as IDR and NeuS); false: the raw images
cameras_file: cameras_sphere.npz
bound_radius: 1.0          # the unit sphere of scale_mat (in its normalised frame)
n_views: all               # training views: all, or a count chosen evenly among the non-eval views
eval_views: 6              # a count spread evenly over the views, or a list of indices
view_seed: 0
cache: true
cache_dir: null            # null: ~/.cache/sdfrecon/multiview
up: [0.0, -1.0, 0.0]       # DTU's world: y points down
plain_background: auto     # no masks: take them from a background of one colour where the views' borders show one; true / false
gt_mesh: null              # a ground-truth mesh in the input's world coordinates (e.g. a DTU STL point set as a mesh)
n_gt_points: 50000
