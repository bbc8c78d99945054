# Volume rendering of an SDF field (sdfrecon/render/volume_renderer.py), for task=fit_images. Read into
# sdfrecon/render/settings.py (RendererSettings), whose defaults equal these values (tests/render/test_settings.py).
defaults:
  - base_volume   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: volume
n_coarse: 64               # stratified samples per ray inside the bounding sphere (no gradients; issue 32, lego 128²
                           # at 600 s, AMD EPYC: 30.43 dB in 2,961 steps against 29.43 in 3,676 at 32; a fit trained
                           # at 32 and rendered at 64: +0.52 dB, so the coarse pass missed surface at 32)
n_fine: 32                 # importance samples drawn from the coarse weights
conservative: true         # fine samples and skipping from the lowest SDF a 1-Lipschitz field can reach between coarse samples
coarse_phase:              # the first `steps` training steps use at most these many samples: the field is still blurry
  steps: 400               # (β large; model.sdf.level_steps holds the finest grid back as long), and a
  n_coarse: 24             # step costs half (make bench-volsdf); 0 steps: off
  n_fine: 16
perturb: true              # jitter samples while training (evaluation never jitters)
chunk: 65536               # rays rendered at once (bounds memory at any image size)
eval_n_coarse: null        # evaluation sample counts (null: the training ones)
eval_n_fine: null
eval_chunk: null           # rays rendered at once in evaluation (null: eval_chunk_samples // samples per ray)
eval_chunk_samples: 65536  # samples per evaluation chunk: 64k keeps the MLP's activations near the cache
weight_threshold: 1.0e-4   # the colour net skips samples of smaller weight
skip_opacity: 1.0e-3       # rays whose coarse opacity is at most this are background, no fine pass
stop_transmittance: 1.0e-3 # samples past the point where the light falls below this are skipped
sampler: hierarchical      # hierarchical (coarse pass + importance samples) | surface (sphere-trace the
                           # SDF to each ray's first crossing, n_fine samples around it, n_coarse in front)
surface_width: null        # surface sampler: half-width of the band sampled (null: 6β or 6/s)
trace_iters: 32            # surface sampler: sphere-tracing steps
occupancy:                 # evaluate the SDF only in cells that may hold density (render/occupancy.py)
  enabled: true
  resolution: 64           # cells per side of the bounding sphere's cube
  update_every: 16         # training steps between rebuilds from the current SDF
  band_scale: 10.0         # keep cells within lipschitz·(half diagonal) + band_scale·β (or /s) of the surface
  lipschitz: 1.5           # the SDF's assumed slope bound (an eikonal-trained net is near 1)
  dilate: 1                # grow the kept region by this many cells (the surface moves between rebuilds)
  never_starve: true       # training rays whose target shows a surface but whose kept cells hold almost
                           # no opacity are evaluated everywhere: a carved-away part can grow back
