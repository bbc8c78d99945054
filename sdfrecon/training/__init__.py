"""Training: the losses (:mod:`.losses`), the optimiser and schedules (:mod:`.optim`), exact
checkpoints (:mod:`.checkpoint`) and the loop both fitting tasks share (:mod:`.loop`)."""
