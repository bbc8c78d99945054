# A folder of photos without poses: camera poses by structure-from-motion (COLMAP through pycolmap, CPU).
#   python -m sdfrecon task=fit_images dataset=photos dataset.root=/data/my_photos
# root holds the photos themselves (*.jpg, *.jpeg, *.png; one size: one camera). SfM runs once and is
# cached in root/sfm/ (a COLMAP model: dataset=colmap dataset.root=… dataset.sparse_dir=sfm/sparse/0
# reads it too); a changed photo or sfm option runs it again. The mesh is written in the SfM world.
defaults:
  - base_photos   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.root}}
kind: photos
root: ???                  # relative to the working directory or the project root
sfm_dir: sfm               # where the SfM model is cached, inside root
masks_dir: null            # masks/<photo stem>.png (white = object), relative to root; null: none
sfm:
  camera_model: SIMPLE_RADIAL  # one shared camera: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL or OPENCV
  single_camera: true      # one camera for every photo (one phone at one zoom); false: one per photo
  max_image_size: 1600     # SIFT on photos scaled to at most this many pixels on the long side
  max_features: 8192       # SIFT features per photo
  matcher: exhaustive      # every pair (up to a few hundred photos); sequential: neighbours in name order (video frames)
  overlap: 10              # sequential: each photo matched with this many successors
  min_registered: 0.5      # the share of the photos that must register (else an error that says why)
  seed: 0                  # the mapper's random seed
size: 128                  # views resized to this width in pixels (aspect kept); null: original
background: [1.0, 1.0, 1.0]  # masked views are composited onto this
bound_center: null         # the bounding sphere in the SfM world; null: from the sparse points (robust)
bound_radius: null
camera_ratio: 2.5          # without points: radius = median camera distance / camera_ratio
holdout_every: 8           # photos 0, k, 2k, ... (in name order) are held out (eval_views: holdout)
n_views: all
eval_views: holdout
view_seed: 0
cache: true
cache_dir: null
up: [0.0, -1.0, 0.0]       # the SfM world has no up; -y is the first camera's up (photos held upright)
plain_background: auto     # no masks: take them from a background of one colour where the views' borders show one; true / false
gt_mesh: null              # a ground-truth mesh in the SfM world
n_gt_points: 50000
