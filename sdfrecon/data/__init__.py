"""Datasets: point clouds and meshes (:mod:`.points`); multi-view images come later."""
