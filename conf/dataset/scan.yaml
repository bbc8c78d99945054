# A simulated depth scan of a mesh (sdfrecon/data/scan_capture.py): VTK depth buffers from a few
# sensor positions, noise along each view ray, nothing behind or underneath, density falling with
# distance and incidence; written as a scan file and read back as a user's would be. The mesh is
# the ground truth (scored over its whole surface: unseen parts count against completeness).
#   python -m sdfrecon task=fit_points dataset=scan dataset.path=procedural:plane dataset.noise=0.002
#   python -m sdfrecon task=fit_points dataset=scan dataset.path=../shared/data/cow.obj dataset.up=[0,1,0]
# A real scan file: dataset=points dataset.path=scan.ply|.xyz|.pts|.las|.laz|.e57 (conf/dataset/points.yaml)
defaults:
  - base_scan   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: ${stem:${.path}}
kind: scan
path: ???                    # a mesh file or procedural:<hex_nut|plane|rods|...>
camera:                      # the sensor positions (the mesh_views camera block)
  kind: fibonacci            # fibonacci: a spiral over an elevation band; ring: one elevation
  n_views: 6                 # depth images
  width: 128                 # pixels per depth image (one point per pixel that sees the mesh)
  height: 128
  fov_deg: 40.0
  radius_factor: 3.0         # sensor distance in half-diagonals of the mesh's bounding box
  min_elevation_deg: -90.0   # the whole sphere (0: the upper hemisphere only, nothing underneath)
  max_elevation_deg: 90.0
  elevation_deg: 30.0        # ring: the elevation
  start_azimuth_deg: 0.0
noise: 0.002                 # std of the error along each view ray, a fraction of the bounding-box diagonal
max_incidence_deg: 80.0      # returns further than this from the surface normal are lost (90: keep all)
origins: true                # write each point's sensor origin (false: bare x y z, as many scanners export)
format: ply                  # ply | xyz
n_held_out: 5000             # points sampled uniformly on the mesh, for scoring completeness over the whole truth
cache_dir: null              # where the scan file is written (null: ~/.cache/sdfrecon/scans)
up: [0.0, 0.0, 1.0]          # the up axis of the sensors' layout and of pictures (the cow is y-up)
