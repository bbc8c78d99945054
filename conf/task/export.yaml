# Export a finished fit_images or fit_points run without training again:
#   python -m sdfrecon task=export run=<run directory or id>
# writes <run>/export/<YYYYmmdd-HHMMSS>/: mesh.ply (+ textured.obj/.mtl/.png and textured.glb for image runs,
# and with task.views.enabled=true new views: views/<rgb|depth|normal>_NNN.png and views/<rgb|depth|normal>.gif/.mp4)
defaults:
  - base_export   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: export
subject: null         # names the run directory only when the export is not placed under its run (a sweep)
resolution: 256       # marching-cubes points per axis over the run's box (any size: meshed in tiles)
level: auto           # auto: the training masks' silhouette level (image runs with masks; else 0), or a number (world units)
box: 1.0              # the box: the bounding sphere's cube (fit_images) or the run's task.mesh.box (fit_points), times this
tile: 256             # grid cells a tile side (a multiple of block): memory is one tile's grid, ~90 MB at 256
block: 8              # marching cubes' coarse blocks (skipped where no surface can cross them)
skip_factor: 1.5
fill_cavities: true   # mesh closed bubbles inside the solid as solid (those within one tile)
vertex_colors: true   # colour mesh.ply's vertices by the colour net (image runs)
clean:
  visible_only: false       # drop the faces no training camera sees within the bounding sphere (image runs)
  min_component_frac: 0.0   # drop components of less area than this fraction of the largest's (0: keep all)
  decimate_faces: null      # null, or decimate to about this many faces (VTK quadric decimation)
texture:
  enabled: true       # image runs: UV atlas (xatlas) + texture baked from the colour net, OBJ/MTL/PNG and GLB
  size: 1024          # texels a side
  padding: 2          # texels between charts
views:
  enabled: false      # image runs: render new views with the run's volume renderer (PNG a frame, and a GIF)
  path: orbit         # orbit: a ring around the bounding sphere's centre, about the dataset's up;
                      # cameras / train: the run's own held-out / training cameras (their size; the orbit keys unused);
                      # dataset: every camera of task.views.dataset, in the run's world (their size)
  frames: 24          # views along the path
  elevation_deg: 30.0 # the ring's height: degrees above its plane, towards the dataset's up
  radius_factor: 1.0  # the ring's radius: the training cameras' mean distance to the centre, times this
  resolution: 256     # pixels a side (square; the training cameras' field of view)
  rgb: true           # colour: views/rgb_NNN.png, views/rgb.gif
  depth: true         # depth along the ray, grey from near (bright) to far on one scale for the path: views/depth_*
  normals: true       # surface normals, (n + 1) / 2 in the scene's axes, white background: views/normal_*
  fps: 12.0           # the videos' frames a second
  video: both         # besides the PNGs, each kind as: gif, mp4 (H.264, imageio-ffmpeg's ffmpeg), both or none
  dataset: null       # path=dataset: a dataset config node, e.g. {kind: nerf_synthetic, root: DIR, split: test}
