# sdfrecon's root config. Pick a task and a scene:  python -m sdfrecon task=render scene=complex
defaults:
  - dataset: null        # chosen by tasks that need one (task=fit_points → bunny)
  - model/sdf: null      # likewise (task=fit_points → geometric)
  - model/color: null    # task=fit_images → fast
  - model/density: null  # task=fit_images → volsdf
  - scene: torus
  - camera: orbit
  - renderer: sphere_tracer
  - task: render         # after the groups a task may override (fit_images → renderer=volume)
  - _self_

device: auto          # auto | cpu | cuda | cuda:N
seed: 0
runs_dir: runs        # where run records go (relative to the working directory)
sweep_name: adhoc     # sweeps write to ${runs_dir}/sweeps/<sweep_name>/<timestamp>/<job>
progress: true        # progress bars on long work
resume: null          # fit tasks: a run directory, or true for the newest run of the task + subject

hydra:
  run:
    dir: ${runs_dir}/${task.name}/${task.subject}/${now:%Y%m%d-%H%M%S-%f}
  sweep:
    dir: ${runs_dir}/sweeps/${sweep_name}/${now:%Y%m%d-%H%M%S-%f}
    subdir: ${hydra.job.num}
  job:
    chdir: false
