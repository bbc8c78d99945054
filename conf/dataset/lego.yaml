# The lego scene (NeRF-synthetic, 100 train views of 800x800, no val/test split: every 10th
# frame is held out for evaluation). Data: ../shared/data/lego (see its README).
defaults:
  - nerf_synthetic
  - _self_

name: lego
root: ../shared/data/lego
gt_mesh: null              # no ground-truth mesh ships with the shared lego
