# sdfrecon's root config. Pick a task and a scene:  python -m sdfrecon task=render scene=complex
defaults:
  - base_config   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - dataset: null        # chosen by tasks that need one (task=fit_points → bunny)
  - model/sdf: null      # likewise (task=fit_points → geometric)
  - model/color: null    # task=fit_images → fast
  - model/density: null  # task=fit_images → volsdf
  - scene: torus
  - camera: orbit
  - renderer: sphere_tracer
  - task: render         # after the groups a task may override (fit_images → renderer=volume)
  - override hydra/launcher: local   # sweeps: joblib processes here (ray_local | ray_cluster | basic)
  - _self_

device: auto          # auto | cpu | cuda | cuda:N
seed: 0
seeds: 1             # sweeps (+sweep=…): run each configuration with seed = 0 … seeds−1 (mean ± std in the report)
runs_dir: runs        # where run records go (relative to the working directory)
sweep_name: adhoc     # sweeps write to ${runs_dir}/sweeps/<sweep_name>/<timestamp>/<job>
progress: true        # progress bars on long work
resume: null          # fit tasks: a run directory, or true for the newest run of the task + subject
run: null             # task=export: the finished run to export, a run directory or a run id
min_free_mb: 512      # refuse to start with less free space under runs_dir (checkpoints, meshes)
threads: auto         # torch threads: auto (one per job when sweep jobs run in parallel, else
                      # torch's default) or a number

hydra:
  run:
    dir: ${runs_dir}/${task.name}/${task.subject}/${now:%Y%m%d-%H%M%S-%f}
  sweep:
    dir: ${runs_dir}/sweeps/${sweep_name}/${now:%Y%m%d-%H%M%S-%f}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    sweep_report:     # after a multirun: note failed jobs, write <sweep dir>/report.md (+ plots)
      _target_: sdfrecon.launch.sweep.SweepReportCallback
      enabled: true
