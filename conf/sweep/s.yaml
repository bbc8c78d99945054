# @package _global_
# NeuS's sharpness s (writeup 4.3): the naive logistic density with fixed s in {10, 50, 100, 500},
# and the unbiased NeuS density learning s (from 20), on the synthetic torus and on lego.
#   python -m sdfrecon +sweep=s [+profile=quick] [dataset=lego]
# The report plots PSNR, Chamfer and the surface's signed bias against s.
defaults:
  - override /task: fit_images
  - override /model/density: neus_naive

sweep_name: s
sweep_point: neus_learned
sweep_points:
  naive_10: {name: neus_naive, s: 10.0, learn_s: false}
  naive_50: {name: neus_naive, s: 50.0, learn_s: false}
  naive_100: {name: neus_naive, s: 100.0, learn_s: false}
  naive_500: {name: neus_naive, s: 500.0, learn_s: false}
  neus_learned: {name: neus, s: 20.0, learn_s: true}

model:
  density:
    name: ${sweep_points[${sweep_point}].name}
    s: ${sweep_points[${sweep_point}].s}
    learn_s: ${sweep_points[${sweep_point}].learn_s}

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      dataset: synthetic,lego
      sweep_point: naive_10,naive_50,naive_100,naive_500,neus_learned
      seed: range(0,${seeds})   # seeds=N repeats each configuration with seed 0 … N−1
