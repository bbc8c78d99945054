# @package _global_
# The assignment's recipe for fitting the bunny: the reference network (ReLU, 6 frequencies),
# 4096 points a step, lr 1e-4, eikonal weight 0.02 on uniform samples, the off-surface term
# exp(-100|f|) with weight 0.1, and a sphere pre-training.
#   python -m sdfrecon +experiment=points_assignment
defaults:
  - override /task: fit_points
  - override /model/sdf: assignment

task:
  train:
    steps: 25000            # the assignment's constant-lr schedule; benchmarks stop it by time
    batch_points: 4096
    n_uniform: 4096
    n_near: 0
    eikonal_on_surface: false
    lr: 1.0e-4
    schedule: constant
    weights:
      surface: 1.0
      eikonal: 0.02
      off_surface: 0.1
      normal: 0.0
      free_space: 0.0       # the project's term, not the assignment's
    pretrain_sphere_steps: 500
