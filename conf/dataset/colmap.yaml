# A COLMAP reconstruction: root/sparse/0/{cameras,images,points3D}.{bin,txt} + root/images/.
#   python -m sdfrecon task=fit_images dataset=colmap dataset.root=/data/my_scene
# SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV (rays through the distortion model);
# training inside the unit bounding sphere; mesh.ply is written back in COLMAP's world.
defaults:
  - base_colmap   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.root}}
kind: colmap
root: ???                  # relative to the working directory or the project root
sparse_dir: sparse/0       # (sparse/ itself when sparse/0 does not exist)
images_dir: images
masks_dir: null            # masks/<image name>[.png], white = object; null: none (RGBA alpha if every image has it)
size: 128                  # views resized to this width in pixels (aspect kept); null: original
background: [1.0, 1.0, 1.0]  # masked views are composited onto this
bound_center: null         # the bounding sphere in COLMAP's world; null: from points3D (robust),
bound_radius: null         #   or from the cameras when the model has no points
camera_ratio: 2.5          # without points: radius = median camera distance / camera_ratio
holdout_every: 8           # images 0, k, 2k, ... (in name order) are held out (eval_views: holdout)
n_views: all
eval_views: holdout
view_seed: 0
cache: true
cache_dir: null
up: [0.0, -1.0, 0.0]       # COLMAP's world has no up; -y is the first camera's usual up
plain_background: auto     # no masks: take them from a background of one colour where the views' borders show one; true / false
gt_mesh: null              # a ground-truth mesh in COLMAP's world
n_gt_points: 50000
