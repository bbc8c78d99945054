"""Geometry: pinhole cameras (:mod:`.camera`), their poses (:mod:`.poses`) and settings
(:mod:`.camera_settings`); triangle meshes (:mod:`.mesh`), marching cubes over an SDF
(:mod:`.meshing`) at the level the silhouettes choose (:mod:`.silhouette_level`); the free space
around a point cloud (:mod:`.carving`)."""
