# Sphere tracing of the scene's SDF (sdfrecon/render/sphere_tracing.py).
defaults:
  - base_sphere_tracer   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: sphere_tracer
eps: 1.0e-5           # convergence threshold |d| < eps (world units)
max_iters: 128        # SDF evaluations per ray at most
compaction: true      # evaluate only the rays still marching
culling: true         # evaluate only the primitives that can be nearest (culling grid)
cull_grid: 32         # culling grid resolution per axis
normals: autograd     # autograd (exact gradient) | central (differences)
shading: lambert      # lambert | rainbow | normals
ambient: 0.25
light_dir: [0.5, -0.4, 1.0]  # towards the light, world coordinates (fixed, so turntables show shading move); null = headlight
background: [1.0, 1.0, 1.0]
color: true           # false: geometry only (depth, mask), no normals or shading
