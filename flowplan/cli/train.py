"""``flowplan train``: config -> Trainer -> fit."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from flowplan.core.errors import FlowplanError
from flowplan.model.baselines import parameter_counts
from flowplan.model.config import load_run_config
from flowplan.train.trainer import Trainer


def run_train(args) -> int:
    cfg = load_run_config(args.config, args.preset)
    if getattr(args, "method", None):
        cfg = replace(cfg, method=args.method)
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise FlowplanError("--max-steps must be >= 1")
        cfg = replace(cfg, train=replace(cfg.train, max_steps=args.max_steps))
    trainer = Trainer(cfg, args.data, args.out, val=args.val, device=args.device, progress=not args.quiet)
    last = Path(args.out) / "checkpoints" / "last.pt"
    if args.resume:
        if not last.exists():
            raise FlowplanError(f"--resume: {last} does not exist")
        trainer.load(last)
    elif last.exists():
        raise FlowplanError(f"{args.out} already holds a run; use --resume or another --out")
    elif getattr(args, "init_from", None):
        n, fresh = trainer.init_from(args.init_from, args.init_scope)
        what = "encoder and dense head" if args.init_scope == "encoder" else "matching weights"
        print(f"{what} initialised from {args.init_from} ({n} tensors"
              + (f"; {len(fresh)} left fresh, e.g. {', '.join(fresh[:3])})" if fresh else ")"))
    if trainer.rank == 0:
        counts = parameter_counts(trainer.cfg.model, trainer.cfg.method)
        print(f"{cfg.method}, preset {cfg.preset}: {counts['total']:,} parameters (encoder {counts['encoder']:,}, "
              f"decoder {counts['decoder']:,}, dense head {counts['dense_head']:,}); "
              f"{len(trainer.train_idx)} training samples on {trainer.device}, world size {trainer.world}")
    out = trainer.fit()
    if trainer.rank == 0:
        print(f"step {trainer.step}: loss {out['loss']:.4f}, best validation {trainer.best_val:.4f}; "
              f"checkpoints in {Path(args.out) / 'checkpoints'}")
    return 0
