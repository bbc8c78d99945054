# @package _global_
# 20 training views against all of them (writeup 4.3), for VolSDF and NeuS, on the synthetic
# torus (dataset=torus_views: anti-aliased renders, 50 training views, 10 held out) and lego (90);
# every job is evaluated on the same held-out views.
#   python -m sdfrecon +sweep=views [+profile=quick] [dataset=lego]
defaults:
  - override /task: fit_images

sweep_name: views

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      dataset: torus_views,lego
      model/density: volsdf,neus
      dataset.n_views: 20,all
      seed: range(0,${seeds})   # seeds=N repeats each configuration with seed 0 … N−1
