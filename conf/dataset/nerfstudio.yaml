# A nerfstudio capture: root/transforms.json (as ns-process-data writes it) and its images.
#   python -m sdfrecon task=fit_images dataset=nerfstudio dataset.root=/data/my_capture
# Poses in OpenGL axes; PINHOLE, SIMPLE_PINHOLE or OPENCV (k1, k2, p1, p2: rays through the
# distortion model); masks from mask_path or RGBA alpha; mesh.ply undoes applied_transform.
defaults:
  - base_nerfstudio   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.root}}
kind: nerfstudio
root: ???                  # relative to the working directory or the project root
transforms: transforms.json
size: 128                  # views resized to this width in pixels (aspect kept); null: original
background: [1.0, 1.0, 1.0]  # masked or RGBA views are composited onto this
bound_center: null         # the scene's bounding sphere in the poses' world; null: from ply_file_path's
bound_radius: null         #   sparse points, or from the cameras (the point they look at)
camera_ratio: 2.5          # without points: radius = median camera distance / camera_ratio
holdout_every: 8           # frames 0, k, 2k, ... are held out (eval_views: holdout)
n_views: all
eval_views: holdout        # holdout, a count, or a list of view indices
view_seed: 0
cache: true
cache_dir: null
up: [0.0, 0.0, 1.0]        # ns-process-data orients +z up
plain_background: auto     # no masks: take them from a background of one colour where the views' borders show one; true / false
gt_mesh: null              # a ground-truth mesh in the input's world (before applied_transform)
n_gt_points: 50000
