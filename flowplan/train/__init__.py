"""Training: the loop (AdamW, EMA, validation, exact resume, DDP). Run configs live in
:mod:`flowplan.model.config`, checkpoint files in :mod:`flowplan.checkpoint`."""
