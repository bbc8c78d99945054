# @package _global_
# A sweep profile that answers its question in a bounded time: each fit_images job trains a short
# run to the end of its own learning-rate schedule (a cosine over `steps`, not the default's 3500
# cut short) on the grid model's 32³ and 64³ levels, and the outputs are trimmed to what the report
# reads (the final evaluation on every held-out view, a 128³ mesh, 8-frame turntables). Measured
# (make bench-sweep; BENCHMARKS.md, "Sweeps that answer"): the views sweep on both datasets with 3
# seeds, 24 jobs two at a time on 2 cores, in 17.4 min; all views ahead of 20 beyond the seed-to-seed
# spread in all four configurations (torus_views and lego, VolSDF and NeuS). For the grid model (the default).
#   python -m sdfrecon +sweep=views +profile=ranking seeds=3        (make sweep-views)
profile: ranking
task:
  train:
    steps: 500
    curvature_decay: [100, 400]   # the default's decay (over 3500 steps) compressed to this length
    checkpoint_every: 1000000     # a job this short is rerun, not resumed
  eval:
    every_steps: 0                # the final evaluation only (all held-out views)
    resolution: 96
    n_samples: 20000
  mesh:
    resolution: 128
  metrics:
    n_samples: 20000
  gif:
    frames: 8
    size: 96
model:
  sdf:
    resolutions: [32, 64]         # no 128³ level: after step 400 it made a CPU step 2-4× dearer, and the
    level_steps: [0, 0]           # ranking shows at 64³ (checked against 3× longer runs, BENCHMARKS.md)
renderer:
  coarse_phase:
    steps: 1000000                # the cheaper sample counts of the default's first 400 steps throughout
