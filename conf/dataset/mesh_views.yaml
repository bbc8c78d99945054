# Multi-view images of a triangle mesh rendered off-screen by VTK (sdfrecon/data/mesh_views.py):
# Phong shading with a specular highlight under two lights fixed in the world, white background,
# soft coverage masks from supersampling. The mesh itself is the ground truth (Chamfer, F-score at
# 1% and 0.5% of its diagonal); world coordinates are the mesh's own (no normalisation).
#   python -m sdfrecon task=fit_images dataset=mesh_views dataset.path=../shared/data/cow.obj dataset.up=[0,1,0]
#   python -m sdfrecon task=fit_images dataset=mesh_views dataset.path=procedural:hex_nut   # or plane, rods
defaults:
  - base_mesh_views   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.path}}       # the file's stem, or the procedural mesh's name
kind: mesh_views
path: ???                    # a mesh file (.ply/.obj/.stl/.vtk, relative to the working directory or the project root) or procedural:<hex_nut|plane|rods>
camera:
  kind: fibonacci            # fibonacci: a spiral over the view sphere (or an elevation band); ring: one elevation
  n_views: 70                # views rendered in all (training + evaluation)
  width: 128
  height: 128
  fov_deg: 40.0              # horizontal field of view (square pixels, centred principal point)
  radius_factor: 3.0         # camera distance in half-diagonals of the mesh's bounding box (3: the bounding sphere fits a 40° view)
  min_elevation_deg: -90.0   # fibonacci: the band of elevations (degrees from the plane perpendicular to `up`)
  max_elevation_deg: 90.0
  elevation_deg: 30.0        # ring: the elevation
  start_azimuth_deg: 0.0     # ring: the first view's azimuth
color: [0.8, 0.55, 0.35]     # material RGB (the mesh's own vertex colours win when it has them and vertex_colors is on)
vertex_colors: true
ambient: 0.2                 # Phong coefficients
diffuse: 0.8
specular: 0.3                # white highlights: the radiance depends on the view direction
specular_power: 20.0
light_dir: [0.4, 0.3, 1.0]   # towards the key light, in the frame (a, b, up) of the up axis; a fill light opposite
fill_intensity: 0.5 
smooth_shading: false        # false: flat triangles (flat faces look flat); true: interpolated normals
supersample: 3               # rendered at 3× the size; RGB and coverage box-averaged down (anti-aliasing, soft masks)
background: [1.0, 1.0, 1.0]
bound: views                 # the bounding sphere from what a capture has: views (the training masks' visual
                             # hull, or without masks the sphere all cameras see); truth (the rendered
                             # scene's own extent: help no capture has)
bound_margin: 1.15           # the sphere (about the hull, or half the bbox diagonal) widened by this bounds the rays
n_views: all                 # training views: all, or a count chosen evenly among the non-eval views
eval_views: 10               # a count spread evenly over the views (70 - 10 = 60 train), or a list of indices
view_seed: 0
n_gt_points: 50000           # ground-truth samples on the mesh (area-weighted) for Chamfer / F-score
gt_mesh: null                # null: the rendered mesh is the ground truth; else another mesh file or procedural:<name>
cache: true                  # renders cached under cache_dir, keyed by the mesh's bytes, every option and the cameras
cache_dir: null              # null: ~/.cache/sdfrecon/multiview
up: [0.0, 0.0, 1.0]          # the up axis of cameras, lights and turntables (the cow is y-up: [0, 1, 0])
plain_background: auto     # no masks: take them from a background of one colour where the views' borders show one; true / false
