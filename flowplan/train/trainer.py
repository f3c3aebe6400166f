"""Training loop: AdamW, warm-up + cosine schedule, gradient clipping, EMA,
periodic validation, best/last checkpoints, exact resume, CSV log, DDP.

Determinism and resume: the sample order of every epoch is a permutation
seeded by (seed, epoch), and the flow noise / time of step k comes from a
generator seeded by (seed, k). A checkpoint stores the epoch and the position
in it, so ``--resume`` continues with exactly the batches and noise an
uninterrupted run would have used (tested: the next-step loss matches).

Multi-GPU / multi-node: run under ``torchrun``; WORLD_SIZE > 1 turns on
DistributedDataParallel (NCCL on CUDA, gloo on CPU); each rank takes every
WORLD_SIZE-th index of the shared permutation; rank 0 logs and checkpoints.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.tensorboard import SummaryWriter

from flowplan.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from flowplan.checkpoint.io import make_checkpoint
from flowplan.checkpoint.migrate import numpy_state_from_plain, numpy_state_to_plain
from flowplan.core.errors import FlowplanError
from flowplan.core.io import write_atomic
from flowplan.core.progress import progress
from flowplan.data.dataset import CacheDataset, collate
from flowplan.data.normalize import Normalizer
from flowplan.model.baselines import build_net
from flowplan.model.config import RunConfig, for_method, run_config_to_dict
from flowplan.train.augment import augment, drop_goal


def lr_factor(step: int, warmup: int, total: int, floor: float = 0.1) -> float:
    """Linear warm-up to 1, then cosine decay to ``floor``."""
    if step < warmup:
        return (step + 1) / warmup
    p = min(1.0, (step - warmup) / max(1, total - warmup))
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * p))


def _dist():
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return world, rank


class Trainer:
    def __init__(self, cfg: RunConfig, data: str | Path, out: str | Path, *, val: str | Path | None = None,
                 device: str | None = None, progress: bool = True):
        self.cfg = cfg = for_method(cfg)
        self.out = Path(out)
        self.world, self.rank = _dist()
        if self.world > 1 and not torch.distributed.is_initialized():
            backend = "nccl" if torch.cuda.is_available() else "gloo"
            torch.distributed.init_process_group(backend)
        if device is None:
            if torch.cuda.is_available():
                device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
            else:
                device = "cpu"
        self.device = torch.device(device)
        self.progress = progress and self.rank == 0
        self.train_set = CacheDataset(data)
        stats = Path(data) / "stats.json"
        if not stats.exists():
            raise FlowplanError(f"{data}: no stats.json; run flowplan preprocess first")
        self.normalizer = Normalizer.load(stats)
        t = cfg.train
        n = len(self.train_set)
        if n == 0:
            raise FlowplanError(f"{data}: the cache holds no samples")
        if val is not None:
            self.val_set, self.val_idx = CacheDataset(val), None
            self.train_idx = np.arange(n)
        else:
            perm = np.random.default_rng([t.seed, 17]).permutation(n)
            k = max(1, int(round(n * t.val_fraction))) if n > 1 else 0
            self.val_set, self.val_idx, self.train_idx = self.train_set, np.sort(perm[:k]), np.sort(perm[k:])
        torch.manual_seed(t.seed)
        self.model = build_net(cfg.method, cfg.model, self.normalizer)
        # the trajectory space's coefficient scales, from the training samples (a resume reloads them)
        self.model.space.fit_scale(self._scale_batches())
        self.model = self.model.to(self.device)
        self.ema = copy.deepcopy(self.model).eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.net: nn.Module = self.model
        if self.world > 1:
            self.net = nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=t.lr, weight_decay=t.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(
            self.opt, lambda s: lr_factor(s, t.warmup_steps, t.max_steps))
        self.step = 0
        self.epoch = 0
        self.pos = 0
        self.best_val = float("inf")
        self.amp_dtype = None
        if t.amp == "auto" and self.device.type == "cuda":
            self.amp_dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp_dtype == torch.float16)

    # --------------------------------------------------------------- batches
    def _scale_batches(self, most: int = 4096, size: int = 256):
        """The first ``most`` training samples in batches (for :meth:`TrajectorySpace.fit_scale`)."""
        idx = self.train_idx[:most]
        for k in range(0, len(idx), size):
            yield collate([self.train_set[int(i)] for i in idx[k:k + size]])

    def _epoch_order(self, epoch: int) -> np.ndarray:
        rng = np.random.default_rng([self.cfg.train.seed, epoch])
        return self.train_idx[rng.permutation(len(self.train_idx))]

    def next_batch(self):
        """The next global batch's share for this rank; advances (epoch, pos)."""
        bs = self.cfg.train.batch_size
        order = self._epoch_order(self.epoch)
        if self.pos + bs > len(order):
            self.epoch += 1
            self.pos = 0
            order = self._epoch_order(self.epoch)
        idx = order[self.pos : self.pos + bs][self.rank :: self.world]
        self.pos += bs
        return collate([self.train_set[int(i)] for i in idx]).to(self.device)

    def _noise(self, step: int) -> torch.Generator:
        g = torch.Generator(device=self.device)
        g.manual_seed(self.cfg.train.seed * 1_000_003 + step * 101 + self.rank)
        return g

    # ------------------------------------------------------------------ step
    def train_step(self) -> dict:
        self.model.train()
        batch = augment(self.next_batch(), self.cfg.train.augment, self._noise(self.step + 7_777_777))
        with torch.autocast(self.device.type, dtype=self.amp_dtype, enabled=self.amp_dtype is not None):
            terms = self.net(batch, self._noise(self.step), self.step)
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(terms.total).backward()
        self.scaler.unscale_(self.opt)
        gnorm = nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.train.grad_clip)
        self.scaler.step(self.opt)
        self.scaler.update()
        self.sched.step()
        with torch.no_grad():
            # warm-up of the EMA decay, so a short run's EMA is not mostly its initial weights
            d = min(self.cfg.train.ema_decay, (1 + self.step) / (10 + self.step))
            for pe, pm in zip(self.ema.parameters(), self.model.parameters()):
                pe.mul_(d).add_(pm.detach(), alpha=1 - d)
            for be, bm in zip(self.ema.buffers(), self.model.buffers()):
                be.copy_(bm)
        self.step += 1
        return {"loss": terms.total.item(), "flow": terms.flow.item(), "encoder": terms.encoder.item(),
                "sigma": terms.log_sigma.exp().mean().item(), "grad_norm": float(gnorm),
                "lr": self.sched.get_last_lr()[0], "samples": batch.batch_size * self.world}

    @torch.no_grad()
    def validate(self, model: nn.Module | None = None) -> float:
        """Mean total loss over up to ``val_batches`` fixed validation batches (fixed noise; without
        goals for a run trained only without them, ``augment.goal_dropout`` 1);
        also sets ``self.last_val`` = {loss, flow, encoder, error} (error: the velocity MSE e,
        comparable across variance couplings, unlike the loss)."""
        model = model or self.ema
        model.eval()
        idx = self.val_idx if self.val_idx is not None else np.arange(len(self.val_set))
        if len(idx) == 0:
            self.last_val = {}
            return float("nan")
        bs = self.cfg.train.batch_size
        rows = []
        # a model trained only without goals is validated as it plans: from the route alone
        goal_free = self.cfg.train.augment.goal_free
        for k in range(min(self.cfg.train.val_batches, math.ceil(len(idx) / bs))):
            b = collate([self.val_set[int(i)] for i in idx[k * bs : (k + 1) * bs]]).to(self.device)
            if goal_free:
                b = drop_goal(b, 1.0, None)
            g = torch.Generator(device=self.device).manual_seed(12345 + k)
            terms = model(b, g)
            rows.append([terms.total.item(), terms.flow.item(), terms.encoder.item(), terms.error.mean().item()])
        mean = np.mean(rows, axis=0)
        self.last_val = dict(zip(("loss", "flow", "encoder", "error"), map(float, mean)))
        return self.last_val["loss"]

    # ----------------------------------------------------------- checkpoints
    def checkpoint(self) -> Checkpoint:
        """The run now as a training checkpoint: EMA weights for inference, the raw model,
        optimiser, scheduler, scaler and RNG states to resume exactly."""
        training = {"model": self.model.state_dict(), "optimizer": self.opt.state_dict(),
                    "scheduler": self.sched.state_dict(), "scaler": self.scaler.state_dict(),
                    "rng_torch": torch.get_rng_state(), "rng_numpy": numpy_state_to_plain(np.random.get_state())}
        return make_checkpoint(self.cfg, self.train_set.features, self.normalizer, self.ema.state_dict(),
                               kind="training", training=training, step=self.step, epoch=self.epoch, pos=self.pos,
                               best_val=None if math.isinf(self.best_val) else self.best_val)

    def save(self, name: str) -> Path:
        return save_checkpoint(self.checkpoint(), self.out / "checkpoints" / name)

    def init_from(self, path: str | Path, scope: str = "encoder") -> tuple[int, list[str]]:
        """Start from another checkpoint's inference (EMA) weights.
        ``scope="encoder"``: the encoder and dense head only (the baselines share the flow model's
        encoder this way); ``"all"``: every tensor whose name and shape match (the consistency
        model from the diffusion model; a model whose head changed from its older run).
        Returns (tensors copied, own tensors left at their initial values)."""
        if scope not in ("encoder", "all"):
            raise FlowplanError(f"init scope {scope!r}: encoder | all")
        ck = load_checkpoint(path)
        if ck.kind == "onnx":
            raise FlowplanError(f"{path}: an ONNX export holds no PyTorch weights to start from")
        src = ck.weights
        own = self.model.state_dict()
        if scope == "encoder":
            take = {k: v for k, v in src.items() if k.startswith(("encoder.", "dense.")) and k in own}
            bad = [k for k, v in take.items() if v.shape != own[k].shape]
            if bad or not take:
                raise FlowplanError(f"{path}: no matching encoder weights ({', '.join(bad[:3]) or 'none found'})")
        else:
            take = {k: v for k, v in src.items() if k in own and v.shape == own[k].shape}
            if not any(k.startswith("encoder.") for k in take):
                raise FlowplanError(f"{path}: no matching encoder weights")
        self.model.load_state_dict(take, strict=False)
        self.ema.load_state_dict(take, strict=False)
        return len(take), sorted(k for k in own if k not in take)

    def load(self, path: str | Path) -> None:
        """Resume from a training checkpoint of this run."""
        ck = load_checkpoint(path, map_location=self.device)
        if ck.training is None:
            raise FlowplanError(f"{path}: a {ck.kind} checkpoint has no training state to resume from")
        st = ck.training
        self.model.load_state_dict(st["model"])
        self.ema.load_state_dict(ck.weights)
        self.opt.load_state_dict(st["optimizer"])
        self.sched.load_state_dict(st["scheduler"])
        self.scaler.load_state_dict(st["scaler"])
        m = ck.meta
        self.step, self.epoch, self.pos = m["step"], m["epoch"], m["pos"]
        self.best_val = float("inf") if m.get("best_val") is None else m["best_val"]
        torch.set_rng_state(st["rng_torch"].cpu())
        np.random.set_state(numpy_state_from_plain(st["rng_numpy"]))

    # ------------------------------------------------------------------ loop
    def fit(self, max_steps: int | None = None) -> dict:
        t = self.cfg.train
        total = max_steps or t.max_steps
        if self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
            write_atomic(self.out / "config.json", json.dumps(run_config_to_dict(self.cfg), indent=1))
        log_path = self.out / "train_log.csv"
        new_log = not log_path.exists()
        bar = progress(total, "train", "step", initial=self.step, disable=not self.progress)
        last = {}
        tb = None
        if self.rank == 0:
            tb = SummaryWriter(str(self.out / "tensorboard"), purge_step=self.step or None)
        with open(log_path, "a", newline="") if self.rank == 0 else open(os.devnull, "w") as fh:
            writer = csv.writer(fh)
            if new_log and self.rank == 0:
                writer.writerow(["step", "loss", "flow", "encoder", "sigma", "grad_norm", "lr", "samples_per_s",
                                 "val_loss", "val_error"])
            while self.step < total:
                t0 = time.perf_counter()
                last = self.train_step()
                sps = last["samples"] / max(time.perf_counter() - t0, 1e-9)
                val = val_err = ""
                if self.step % t.val_every == 0 or self.step == total:
                    v = self.validate()
                    val, val_err = f"{v:.5f}", f"{self.last_val.get('error', float('nan')):.5f}"
                    if self.rank == 0 and v < self.best_val:
                        self.best_val = v
                        self.save("best.pt")
                    last["val_loss"] = v
                if self.rank == 0:
                    for k in ("loss", "flow", "encoder", "sigma", "grad_norm", "lr"):
                        tb.add_scalar(f"train/{k}", last[k], self.step)
                    tb.add_scalar("train/samples_per_s", sps, self.step)
                    if val:
                        tb.add_scalar("val/loss", last["val_loss"], self.step)
                        tb.add_scalar("val/velocity_error", self.last_val.get("error", float("nan")), self.step)
                    writer.writerow([self.step, f"{last['loss']:.5f}", f"{last['flow']:.5f}",
                                     f"{last['encoder']:.5f}", f"{last['sigma']:.5f}", f"{last['grad_norm']:.4f}",
                                     f"{last['lr']:.6g}", f"{sps:.1f}", val, val_err])
                    if self.step % t.checkpoint_every == 0 or self.step == total:
                        fh.flush()
                        self.save("last.pt")
                bar.set_postfix(loss=f"{last['loss']:.3f}", sps=f"{sps:.0f}")
                bar.update(1)
        bar.close()
        if tb is not None:
            tb.close()
        return last


def export_weights(checkpoint: str | Path, out: str | Path) -> Path:
    """A slim inference checkpoint of a training checkpoint: the EMA weights and the metadata,
    without optimiser and RNG state (about a third of the size)."""
    return save_checkpoint(load_checkpoint(checkpoint).slim(), out)
