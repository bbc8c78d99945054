"""The record layer, torch-free (standard library and orjson; the report's figures lazily import
matplotlib and PIL): run records (:mod:`.runs`), written atomically (:mod:`.atomic`) and found on
disk (:mod:`.scan`); where runs stand (:mod:`.status`); the headline numbers of a run
(:mod:`.headline`) and statistics over seeds (:mod:`.replicates`); sweep reports (:mod:`.report`).
The results service reads records through this package alone."""
