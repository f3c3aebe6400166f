"""Checkpoints as data, not code (STYLE.md): read once, format and version checked,
older layouts migrated in one place, the network rebuilt from plain metadata.

A file is ``torch.save`` of ``{"format", "version", "meta", "weights", "training"}``:
``meta`` a JSON string (run config, feature layout, normalisation, sampler
calibration, step), ``weights`` the inference state dict (EMA weights of a training
run), ``training`` (training checkpoints only) the optimiser, scheduler, scaler and
RNG states as tensors and numbers. It is read with ``torch.load(weights_only=True)``,
whose unpickler builds only tensors and plain containers: a file whose pickle would
call anything else (run a command) is refused with a one-line error, and nothing runs.
"""

from flowplan.checkpoint.io import (FORMAT, VERSION, Checkpoint, build_net, load_checkpoint, resolve,
                                    save_checkpoint, shipped, upgrade_checkpoint)

__all__ = ["FORMAT", "VERSION", "Checkpoint", "build_net", "load_checkpoint", "resolve", "save_checkpoint", "shipped",
           "upgrade_checkpoint"]
