# @package _global_
# VolSDF, the naive NeuS density and unbiased NeuS side by side (each with its learnable beta or
# s from its default), on the synthetic torus and on lego.
#   python -m sdfrecon +sweep=density [+profile=quick] [dataset=lego]
defaults:
  - override /task: fit_images

sweep_name: density

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      dataset: synthetic,lego
      model/density: volsdf,neus_naive,neus
      seed: range(0,${seeds})   # seeds=N repeats each configuration with seed 0 … N−1
