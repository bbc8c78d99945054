# @package _global_
# Fit a neural SDF to a point cloud (surface + eikonal losses), then mesh it by marching cubes.
#   python -m sdfrecon task=fit_points dataset=bunny
#   python -m sdfrecon task=fit_points dataset=mesh dataset.path=../shared/data/cow.obj
#   python -m sdfrecon +experiment=points_assignment        # the assignment's recipe
defaults:
  - base_fit_points@task   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - override /dataset: bunny
  - override /model/sdf: geometric_residual   # the MLP + a 64³ grid of offsets near the data

task:
  name: fit_points
  subject: ${dataset.name}
  box_fill: 0.8               # the input's largest half-extent maps to 0.8 in the network's [-1, 1]³

  train:
    steps: 1200               # ~30 s on a 2-core CPU (make bench-points)
    max_steps: null           # stop after this many steps (null: steps, the schedule's length; a cosine holds its floor past it)
    max_seconds: null         # stop after this much training time (evaluation excluded)
    schedule_clock: steps     # steps | budget: with max_seconds, budget runs the schedules on the larger of the
                              # step's and the time's share of the budget (unmeasured on point fits)
    batch_points: 2500        # surface points per step (capped at the training set's size)
    n_uniform: 512            # eikonal / off-surface samples, uniform in the box
    n_near: 512               # eikonal samples near the surface points (512 + 512 against 1024 + 1024:
                              # 1.5x the steps in 30 s, the bunny's held-out 0.21% -> 0.13% at 30 s)
    near_sigma: 0.01          # std of the near-surface offsets (normalised units)
    eikonal_on_surface: false # eikonal term on the surface points too (a double backward for them)
    lr: 3.0e-3
    weight_decay: 0.0
    schedule: cosine          # constant | cosine | exponential | step
    min_lr_factor: 0.1
    gamma: 0.1
    step_size: 1000
    warmup_steps: 0
    weights:
      surface: 1.0
      eikonal: 0.1
      off_surface: 0.0        # the assignment's exp(-100|f|) on uniform samples (it uses 0.1)
      normal: 1.0             # 1 - cos(grad f, n) where the data has normals (thin parts need them:
                              # the plane's accuracy 4.2% -> 0.11% of the diagonal, make bench-geometry)
      free_space: 1.0         # relu(δ - margin - |f|) off the surface, δ the distance to the nearest point
                              # (no surface where there is no data: a raw plane's accuracy 4.4% -> 0.8%)
      unsigned: 0.0           # | |f| - δ | on the near-surface samples (SAL: sign-agnostic distance)
      curvature: 0.0          # mean |Δf| on the near-surface samples (central differences of curvature_step)
      rays: 1.0               # a scan's view segments are free space: relu(δ - margin - f) on samples of them
      residual: 0.1           # the grid of offsets' mean squared gradient (model/sdf=geometric_residual): smooth unless
                              # the data asks (dev stool of rods: 0 -> 1 component, NC 0.940 -> 0.949; 1: 2 components)
    estimate_normals_k: 0     # without normals in the data: estimate them (up to sign) from this many
                              # nearest points, for a sign-agnostic normal term (0: off)
    eikonal_raw: [0, 200, 0.1]  # without (or not using) normals: the eikonal weight from ×1 at step 0
                              # linearly to ×0.1 at step 200 (null: constant); thin parts of a raw scan
                              # sharpen instead of ballooning (the raw plane at 60 s: accuracy 0.8% -> 0.09%)
    carve:                    # occupancy carving: free space (beyond `clearance` point spacings from every
                              # point) connected to the box's boundary is outside, and the free-space term
                              # is signed there: a raw scan's film between thin parts flips to outside
      clearance: 5.0          # point spacings (0: off); scan holes wider than about this leak into the interior
                              # (a raw stool of rods at 60 s: F@1% 0.77 -> 0.995, make bench-geometry)
      resolution: 64          # voxels per axis over the network's box
    scan:                     # points with sensor origins (a scan: dataset=scan, or a file that has them);
                              # null: the origins unused (sdfrecon/geometry/view_rays.py)
      orient_normals: true    # no normals in the data: estimate them from normals_k neighbours and turn
                              # them toward their sensor, for the oriented normal term ...
      normals_k: 16
      normals_min_planarity: 0.9  # ... trusted where 1 - λ0/λ1 of the neighbourhood is at least this (a rod
                              # a few points across is a line: its normal is any direction around it) ...
      normals_min_cos: 0.3    # ... and the ray meets it within acos(0.3) = 73° (grazing: its sign is a guess)
      hold_eikonal_share: 0.5 # the eikonal weight held at 1 only when this share of points have trusted
                              # normals, else it decays as for a raw cloud (dev shapes seen from above, 60 s:
                              # a stool of rods F@1% 0.83 -> 0.995, another 0.75 -> 0.86, knots 0.95 -> 0.97,
                              # plates 0.994 -> 0.995; the four bench shapes were not tuned on)
      ray_samples: 512        # free-space samples a step on the sensor -> point segments (0: off) ...
      ray_stop: 3.0           # ... trusted up to this many × max(noise estimated from the points, spacing)
                              # short of the point; the margins of the free-space terms scale the same way
      behind_samples: 512     # samples a step on the rays' continuation behind their point (0: off), up to ...
      behind_depth: 16.0      # ... this many × the same; the free-space bound there (signed where the carving says
                              # outside): a surface seen from one side
                              # (a wing from above) does not grow a slab beneath it (8 → 16 on a dev plate
                              # shape seen from above: F@1% 0.67 → 0.99; the bench shapes were not tuned on)
      behind_unsigned: true   # ... and unsigned where it has not (false: no bound where nothing says outside)
      behind_sign: carving    # what says outside there: carving (the flood and the crossed voxels) | rays (the crossed
                              # voxels alone: the flood runs into a solid whose far face no sensor saw)
      ray_cap: null           # the bound on the segments at most this × the same (null: uncapped; a segment
                              # passing an unseen surface is nearer to it than to any point)
      carve_rays: true        # free voxels the segments cross are outside in the carving grid
      block_hidden: true      # the carving's flood does not enter voxels hidden from every sensor (in a shadow, on no
                              # ray that went on to a point) and enclosed (hidden_enclosed): a solid seen from one side is not
                              # hollowed out through its unseen side (sdfrecon/geometry/visibility.py; at most 64 distinct
                              # origins; 14 dev rows' mean Chamfer-L1 0.223% -> 0.165%, the ball from above 0.917% -> 0.486%;
                              # README: What the sensors could not see)
      unknown_pixels: 4       # with block_hidden: a sensor's pixel without a return: unknown within this many pixels of a return (a lost
                              # grazing return), background beyond
      hidden_bound: true      # the free-space bound in the hidden voxels too (false: none there)
      hidden_erode: 0         # the hidden voxels eroded by this many voxels first (the flood enters a rim that thin;
                              # 2 on the dev stool from above: 0.437% -> 0.463%, 4 components)
      hidden_enclosed: 0.5    # a hidden voxel walls the flood only where this share of its 26 rays meets the data through
                              # hidden space (0: every hidden voxel): a solid's unseen inside is enclosed from above and
                              # around, a plate's unseen shadow from above alone (sdfrecon/geometry/visibility.py; 0 with
                              # bound_depth 0 on the dev rows: mean Chamfer-L1 0.222%)
      hidden_pairs: 0         # ... and where at least this many of its 13 lines (a direction and its opposite) meet the data
                              # both ways (0: off): a solid's seen sides face each other across its inside, the wedge under
                              # a sloping plate or beside a body is met one way only
      shadow_cap: null        # in the hidden voxels that are not walls (a plate's open shadow) the free-space bound at most
                              # this × the reach (null: uncapped): the nearest data may be far, an unseen surface near
      rim_thickness: false    # a plate's thickness read off its rim (the edge face low sensors see), and the space past it
                              # along -normal outside (sdfrecon/geometry/rim_thickness.py; the term rim, weights.rays)
      rim_samples: 512        # ... samples a step past the thickness (0: off)
      bound_depth: 12.0       # with hidden_bound: the bound holds only in the walls farther than this many point spacings
                              # from the data (0: in all of them): near the data a wall is the unseen side of a seen
                              # surface (a plate's underside), deep inside the bound keeps that side from caving in (0 on the
                              # dev rows: 0.207%; the plates from above 0.235% -> 0.171%, the stool 0.401% -> 0.309%)
      near_walls: lifted      # with bound_depth, the bound in the walls within the carving's clearance of the data (a plate's
                              # unseen underside lies there): lifted | bounded | shadow (lifted only next to a solid's inside, not
                              # next to the layer of walls over a plate's open shadow, which keeps the bound too) | layer (lifted
                              # but in that layer)
      residual: true          # the grid of offsets (model/sdf=geometric_residual) moves on a scan only; elsewhere it is
                              # off and the network is the MLP's (clean samples at 60 s: the cow 0.058% -> 0.075%, the
                              # nut 0.063% -> 0.098% with it on; a scan's stool of rods 2 -> 1 component)
    curvature_step: 0.01      # the curvature term's difference step, network units
    off_surface_scale: 100.0
    free_space_margin: 2.0    # the free-space term's margin, in point spacings (median nearest-neighbour distance)
    residual_support: 1       # with a residual grid moving (scan.residual): only its vertices within this many
                              # cells of a data point move (-1: all); elsewhere the field is the MLP's
    pretrain_sphere_steps: 0  # fit the SDF of a sphere first (the assignment's initialisation)
    pretrain_radius: 0.5
    max_nan_steps: 20         # steps with NaN/Inf loss are skipped; abort after this many
    checkpoint_every: 200     # steps
    keep_checkpoint: weights  # a completed run keeps: full (exact continuation), weights (model only) or none;
                              # an interrupted or failed run always keeps its last full checkpoint

  eval:
    every_steps: 400          # mesh + metrics logged to metrics.jsonl (0: never during training)
    at_seconds: []            # also evaluate when training time passes these marks
    resolution: 128           # marching cubes of these meshes (null: the final mesh's, raised for thin parts)
    n_samples: 20000

  mesh:
    resolution: 256           # final marching cubes, points per axis over the box ...
    cells_across: 3           # ... raised until the thinnest part (probed from the data along -∇f) spans this
                              # many cells, so no part falls between the grid points (0: fixed resolution)
    max_resolution: 512
    box: 1.0                  # half-size of the marching-cubes box in normalised units
    block: 8
    skip_factor: 1.5
    largest_component: false
    min_points: 16            # components fewer data points support (each point: its nearest vertex, within 3 x
                              # max(noise, spacing)) are dropped as specks around stray returns (0: none)

  metrics:
    tau_frac: 0.01            # F-score threshold as a fraction of the ground truth's diagonal
    n_samples: 50000

  gif:
    frames: 24
    size: 256
    fps: 12
