# @package _global_
# A quick profile for tests and demos: each fit_images job takes about a minute on one core of
# this 2-core machine (a sweep runs two at once), at the cost of accuracy. Add it to any run or
# sweep:  python -m sdfrecon +sweep=beta +profile=quick
profile: quick
task:
  train:
    steps: 200
  eval:
    every_steps: 100
    n_views: 4                # the first 4 evaluation views (the same ones in every job)
    resolution: 64
    n_samples: 10000
  mesh:
    resolution: 128
  metrics:
    n_samples: 20000
  gif:
    frames: 8
    size: 96
