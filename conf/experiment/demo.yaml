# @package _global_
# The end-to-end demo behind `make run`: VolSDF reconstruction of the synthetic torus from 45
# views of 64x64 (5 more held out), a few minutes on a 2-core CPU; prints PSNR/SSIM, Chamfer and
# F-score against the exact torus, and the paths of the mesh and the GIFs.
#   python -m sdfrecon +experiment=demo
defaults:
  - override /task: fit_images
  - override /dataset: synthetic
  - override /scene: torus

task:
  train:
    steps: 800
  eval:
    every_steps: 200
