# @package _global_
# Fit a neural SDF + colour field to posed images by volume rendering (VolSDF density).
#   python -m sdfrecon task=fit_images                         # synthetic torus (make run)
#   python -m sdfrecon task=fit_images dataset=lego            # lego at 128x128
#   python -m sdfrecon +experiment=images_assignment dataset=lego   # the assignment's setting
defaults:
  - base_fit_images@task   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - override /dataset: synthetic
  - override /model/sdf: grid
  - override /model/color: fast
  - override /model/density: volsdf
  - override /renderer: volume

model:
  sdf:
    init_radius: 0.9          # start as a sphere holding the whole scene (radius in bounding-sphere
                              # radii): carving from outside leaves solids, growing leaves shells
  background:                 # beyond the bounding sphere (sdfrecon/models/background.py)
    kind: auto                # auto: directional exactly when the dataset has no masks; constant
                              # (the dataset's background colour); directional (learned from the
                              # ray's direction: an environment at infinity, for unmasked captures)
    n_frequencies: 4
    hidden: 32
    n_layers: 2

task:
  name: fit_images
  subject: ${dataset.name}

  train:
    steps: 3500               # ~10 min on lego 128² on a 2-core CPU (make bench-volsdf)
    max_steps: null           # stop after this many steps (null: steps, the schedule's length; a cosine holds its floor past it)
    max_seconds: null         # stop after this much training time (evaluation excluded)
    schedule_clock: budget    # steps | budget: with max_seconds, budget runs the learning rate and curvature_decay on the
                              # larger of step/steps and train_seconds/max_seconds, so a time budget ends on the
                              # schedule's tail (low rate, curvature decayed); steps: the budget cuts it short (dev at
                              # 420 s, budget vs steps: thin_rods_12 Chamfer 0.56% vs 0.64%, NC 0.940 vs 0.946; genus_60 0.29% vs 0.28%;
                              # the default since lego 128² at 600 s ends on the tail on any machine: issue 32)
    batch_rays: 1024
    hit_fraction: 0.25        # at least this share of each batch from rays whose pixel shows the object
                              # (mask ≥ 0.5; extra draws only where it covers less; null: uniform): thin
                              # parts covering a few % of the pixels keep their signal and are not carved
    photometric: l1           # l1 | mse
    lr: 3.0e-3                # the grids learn at lr × model.sdf.lr_factor
    weight_decay: 0.0
    schedule: cosine          # constant | cosine | exponential | step
    min_lr_factor: 0.1
    gamma: 0.1
    step_size: 1000
    warmup_steps: 0
    weights:
      rgb: 1.0
      eikonal: 0.1
      off_surface: 0.0        # the assignment's exp(-100|d|) on uniform samples
      mask: 0.01              # opacity vs coverage (alpha / hit masks): no background-coloured solids
      curvature: 5.0e-4       # mean |Δf| near the surface (needs gradient=numerical): flat faces stay flat
      volume: 0.0             # mean occupancy sigmoid(-d/τ) of the renderer's samples: a small inward pressure, so
                              # what no image constrains (a textureless face's depth, the hull's fill) is empty
      background_match: 0.01  # no masks: optical depth of rays whose pixel the learned background explains
    mask_loss: bce            # bce (in optical depth: carves thick solids) | l1
    mask_edge_px: 1           # the mask term skips pixels this close to a coverage edge (0: none):
                              # there a grazing ray's opacity pulls the surface in by a few β
    gradient: numerical       # eikonal (and curvature) by central differences one finest-grid cell
                              # wide (Neuralangelo: a cell-sized bump costs), or autograd
    fd_step: null             # the difference step in network units (null: the finest grid cell in use)
    volume_width: null        # the volume term's τ, network units (null: the finite-difference step)
    volume_decay: null        # [start, end] steps: the volume weight falls linearly to 0 (null: constant)
    view_ramp: [1500, 2500]   # [start, end] steps: the colour's view dependence rises linearly from 0 to full
                              # (null: full from step 0); view-independent early, every view must agree on a
                              # point's colour, so the images carve what a view-dependent colour paints over
                              # (robust dev, 420 s: thin_plates_20 Chamfer 1.281% -> 0.778%, deep_concave_70
                              # 0.816% -> 0.847%; lego 128² 30.41 dB at 600 s)
    curvature_decay: [200, 2500]  # [start, end] steps: the curvature weight falls linearly to 0 (null:
                              # constant): smooth while the shape forms, then let detail in (lego
                              # 128² at 600 s: 28.6 dB without the term, 24 dB with it constant,
                              # 28.8 ending at step 1200, 27.9 at 2500, where the nut's faces are flat: NC 0.973)
    curvature_floor: 0.0      # the curvature weight's factor once curvature_decay has ended (0: none)
    n_eik_uniform: 512        # eikonal points uniform in the network's box
    n_eik_near: 512           # eikonal points drawn from the samples the renderer evaluated
    off_surface_scale: 100.0
    start: auto               # the SDF's start shape: hull (the training masks' visual hull, written into the
                              # grid SDF as its prior: thin and separate parts exist at step 0), sphere
                              # (model.sdf.init_radius), or auto (hull where the views have masks and the SDF is a grid)
    hull:                     # the visual hull (sdfrecon/data/visual_hull.py)
      resolution: 128         # vertices per axis over the bounding sphere's box
      min_votes: 2            # carve a vertex that this many cameras see outside their masks (1: the strict hull)
      dilate_px: 1            # a mask pixel counts as object within this many pixels of coverage > threshold
      threshold: 0.05
      min_seen: 0.25          # and a vertex under this share of the cameras see (the frames' edges: no side view carves it)
    pretrain_sphere_steps: 0  # regress a sphere's SDF first (the assignment's initialisation)
    pretrain_radius: 0.5
    max_nan_steps: 20
    checkpoint_every: 250
    keep_checkpoint: weights  # a completed run keeps: full (exact continuation), weights (model only) or none;
                              # an interrupted or failed run always keeps its last full checkpoint

  eval:
    every_steps: 500          # PSNR/SSIM on the eval views (+ geometry) into metrics.jsonl; 0: never
    at_seconds: []            # also evaluate when training time passes these marks
    n_views: 25               # evaluate on at most n eval views, evenly spaced (a Blender test split has
                              # 200: 90 s at 128²); null: all. The final evaluation always uses all
    geometry: true            # Chamfer / F-score of a mesh where the dataset has an exact surface
    zero_level: false         # also score the same fit meshed at the zero level (<metric>_zero_level)
    save_meshes: false        # keep each evaluation's mesh as eval/mesh_<at>.ply
    resolution: 96
    n_samples: 20000
    # collapse rule, applied after every output is written: held-out PSNR below the empty scene's
    # + collapse_margin_db, no mesh, or a speck of a mesh (bounding-box diagonal below
    # collapse_min_extent × the bounding sphere's diameter, or, where the dataset has an exact
    # surface, under collapse_min_recall of it within collapse_recall_tau_frac of the diagonal of
    # the mesh) → summary.collapsed and, if fail_on_collapse, the run fails (CollapseError)
    fail_on_collapse: true
    collapse_margin_db: 1.0
    collapse_min_extent: 0.1
    collapse_min_recall: 0.05
    collapse_recall_tau_frac: 0.1

  mesh:
    resolution: 192
    box: 1.0                  # half-size of the marching-cubes cube, in bounding-sphere radii
    block: 8
    skip_factor: 1.5
    largest_component: false
    fill_cavities: true       # closed bubbles of positive distance inside the solid are meshed solid: no camera
                              # sees them, and behind an opaque surface nothing stops a learnt SDF growing them
    vertex_colors: true       # colour mesh.ply's vertices by the colour net, seen head-on from outside
    level: auto               # the isosurface meshed: auto, the level whose silhouettes match the training masks
                              # (VolSDF renders its silhouette 2-3 beta outside its zero level); or a number, world units

  metrics:
    tau_frac: 0.01
    n_samples: 50000

  gif:
    frames: 24
    size: 128
    fps: 12
    elevation_deg: 30.0
