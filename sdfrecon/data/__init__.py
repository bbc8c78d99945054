"""Datasets: point clouds and meshes (:mod:`.points`), posed multi-view images (:mod:`.multiview`)."""
