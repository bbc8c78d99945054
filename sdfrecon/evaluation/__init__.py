"""Evaluation of a fit against the ground truth: geometry and image metrics (:mod:`.metrics`), the
per-vertex error written beside a mesh (:mod:`.mesh_error`) and the collapse rule of
``task=fit_images`` (:mod:`.collapse`)."""
