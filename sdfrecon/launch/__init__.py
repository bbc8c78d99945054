"""Launching sweeps: Hydra multirun support and the report hook (:mod:`.sweep`), the Ray
launchers' logic (:mod:`.ray_launcher`) and what every node shares with the driver, checked
(:mod:`.cluster`). None of it imports torch."""
