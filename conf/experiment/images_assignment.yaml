# @package _global_
# The assignment's VolSDF setting: the reference networks (SDF 3->39, 5x128 ReLU; colour net the
# same with a sigmoid head), 128 stratified samples per ray in the bounding sphere (from the first
# step: no coarse phase), 1024 rays a step, alpha = 10 and beta = 0.05 fixed, lr 5e-4, sphere
# pre-training, eikonal 0.02, off-surface 0.1.
#   python -m sdfrecon task=fit_images +experiment=images_assignment dataset=lego
defaults:
  - override /task: fit_images
  - override /model/sdf: assignment
  - override /model/color: assignment

model:
  density:
    alpha: 10.0
    beta: 0.05
    learn_beta: false

renderer:
  n_coarse: 128
  n_fine: 0
  skip_opacity: 0.0
  stop_transmittance: 0.0
  conservative: false
  coarse_phase:
    steps: 0         # 128 samples from the first step

task:
  train:
    lr: 5.0e-4
    schedule: constant
    photometric: mse
    weights:
      rgb: 1.0
      eikonal: 0.02
      off_surface: 0.1
      mask: 0.0
      curvature: 0.0
    gradient: autograd   # the assignment's eikonal: autograd gradients of its MLP
    hit_fraction: null   # rays uniform over the pixels
    n_eik_uniform: 1024
    n_eik_near: 0
    pretrain_sphere_steps: 1000
    pretrain_radius: 0.5
