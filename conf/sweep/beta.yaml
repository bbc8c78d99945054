# @package _global_
# VolSDF's beta (writeup 4.2): fixed beta in {0.005, 0.01, 0.05, 0.1, 0.5} with alpha = 1/beta,
# and one run that learns beta (from 0.05), on the synthetic torus and on lego.
#   python -m sdfrecon +sweep=beta                    # the real profile (3500 steps a job)
#   python -m sdfrecon +sweep=beta +profile=quick     # about a minute a job
#   python -m sdfrecon +sweep=beta dataset=lego       # one dataset only
#   python -m sdfrecon +sweep=beta hydra.mode=RUN sweep_point=fixed_0.01   # one point, one run
# The report (python -m sdfrecon.records.report <sweep dir>, written at the end) plots PSNR, Chamfer and
# the surface's signed bias against beta.
defaults:
  - override /task: fit_images
  - override /model/density: volsdf

sweep_name: beta
sweep_point: learned
sweep_points:                 # the sweep's points (hydra.sweeper.params.sweep_point picks them)
  fixed_0.005: {beta: 0.005, learn_beta: false}
  fixed_0.01: {beta: 0.01, learn_beta: false}
  fixed_0.05: {beta: 0.05, learn_beta: false}
  fixed_0.1: {beta: 0.1, learn_beta: false}
  fixed_0.5: {beta: 0.5, learn_beta: false}
  learned: {beta: 0.05, learn_beta: true}

model:
  density:
    alpha: null               # alpha = 1/beta
    beta: ${sweep_points[${sweep_point}].beta}
    learn_beta: ${sweep_points[${sweep_point}].learn_beta}

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      dataset: synthetic,lego
      sweep_point: fixed_0.005,fixed_0.01,fixed_0.05,fixed_0.1,fixed_0.5,learned
      seed: range(0,${seeds})   # seeds=N repeats each configuration with seed 0 … N−1
