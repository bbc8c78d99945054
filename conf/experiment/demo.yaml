# @package _global_
# The end-to-end demo behind `make run`: VolSDF reconstruction of the synthetic torus from 100
# views of 64x64 (10 more held out), about 3 minutes on a 2-core CPU; prints PSNR/SSIM, Chamfer
# and F-score against the exact torus, and the paths of the mesh and the GIFs.
#   python -m sdfrecon +experiment=demo
defaults:
  - override /task: fit_images
  - override /dataset: synthetic
  - override /scene: torus

dataset:
  camera:
    n_views: 110   # a 64² pixel is 1.5% of the torus' diagonal: 100 views pin the surface to a
  eval_views: 10   # fraction of it (45 views left it 0.8% inside at 800 steps)

task:
  train:
    steps: 700         # 0.12% Chamfer-L1, 1 component, 3 min in all (the mesh at the silhouettes' level,
                       # task.mesh.level=auto; at the zero level 900 steps gave 0.49%)
    curvature_decay: [200, 1200]  # the recipe measured for the demo (the default fades it out by step 2500,
                                  # past the demo's end)
    view_ramp: null    # the view direction from step 0: the default lets it in from step 1500, past the demo's end
                       # (700 steps, AMD EPYC, 2026-12-24: 0.122% Chamfer-L1 without the ramp, 0.157% with it)
    hit_fraction: 0.65  # the torus covers 31% of its rays: half of each batch drawn from the hits
                        # (0.45% Chamfer-L1 at 800 steps against 0.84% at 900 uniform, and faster steps)
  eval:
    every_steps: 300
