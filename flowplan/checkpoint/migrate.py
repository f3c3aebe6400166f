"""Every change of the checkpoint layout, in one place: a function per version step
that turns the plain data of version n into version n + 1. Loading applies them in
order, so code elsewhere sees only the current layout."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import torch

from flowplan.core.errors import FlowplanError
from flowplan.data.features import FEATURE_PRESETS


def _v1_to_v2(raw: dict, where: str) -> dict:
    """Version 1 (``"format": "flowplan-weights/1"`` / ``"flowplan-checkpoint/1"``): one flat
    dict. Older runs stored no feature layout (it was the preset's), no method (flow), and
    trained the transformer baseline without a spline head in normalised units."""
    config = json.loads(json.dumps(raw["config"]))  # tuples -> lists: plain JSON from here on
    config.setdefault("method", "flow")
    model = config["model"]
    model["transformer"] = {"basis": 0, "loss_space": "normalized", **model.get("transformer", {})}
    preset = config["preset"]
    features = raw.get("features")
    if features is None:
        if preset not in FEATURE_PRESETS:
            raise FlowplanError(f"{where}: preset {preset!r} unknown and no feature layout stored")
        features = asdict(FEATURE_PRESETS[preset])
    training = raw["format"].startswith("flowplan-checkpoint")
    meta = {"kind": "training" if training else "weights", "config": config, "features": features,
            "normalizer": raw["normalizer"], "step": raw.get("step"), "best_val": raw.get("best_val"),
            "sampler": raw.get("sampler"), "calibration": raw.get("calibration")}
    if training:
        meta.update(epoch=raw["epoch"], pos=raw["pos"])
        state = {k: raw[k] for k in ("model", "optimizer", "scheduler", "scaler")}
        state["rng_torch"] = raw["rng"]["torch"]
        state["rng_numpy"] = numpy_state_to_plain(raw["rng"]["numpy"])
        weights = raw["ema"]
    else:
        state, weights = None, raw["model"]
    return {"version": 2, "meta": meta, "weights": weights, "training": state}


def numpy_state_to_plain(state) -> dict:
    """``np.random.get_state()`` (a tuple holding an ndarray) as tensors and numbers."""
    if isinstance(state, dict):
        return state
    name, keys, pos, has_gauss, cached = state
    return {"name": str(name), "keys": torch.as_tensor(keys.astype("int64")), "pos": int(pos),
            "has_gauss": int(has_gauss), "cached_gaussian": float(cached)}


def numpy_state_from_plain(d: dict):
    return (d["name"], d["keys"].numpy().astype(np.uint32), d["pos"], d["has_gauss"], d["cached_gaussian"])


def retire_encoder_options(config: dict, where: str, unnamed_context: str = "pooled") -> dict:
    """A checkpoint's plain config without the encoder options flowplan no longer has, or an
    error naming the file where its network needs one: ``context`` (only the per-slot layout is
    left; ``unnamed_context`` is what a config that does not name one was trained with: pooled
    for checkpoint files, which named it from version 2 on; per-slot for ONNX exports, whose
    configs named it until it was retired), ``map_frame`` and ``map_detail`` (only the ego frame
    is left)."""
    enc = config.get("model", {}).get("encoder", {})
    if enc.get("context", unnamed_context) != "slots":
        raise FlowplanError(f"{where}: its encoder pools the context agents (context: pooled), a layout "
                            "flowplan no longer builds; retrain it (the presets use the per-slot one)")
    if enc.get("map_frame", "ego") != "ego" or enc.get("map_detail", 0):
        raise FlowplanError(f"{where}: its encoder sees the map in each polyline's own frame (map_frame: local), "
                            "which flowplan no longer builds; retrain it")
    for key in ("context", "map_frame", "map_detail"):
        enc.pop(key, None)
    return config


#: options flowplan had that change only how a network was trained, not the network or how it plans
#: (key path in the run config -> the commit that removed it, after its measurement lost): a
#: checkpoint trained with one loads as the network it is; a YAML config naming one is still an error
RETIRED_TRAINING_OPTIONS = {
    ("train", "augment", "goal_jitter"): "8583eaa",
    ("train", "augment", "goal_scale"): "8583eaa",
    ("train", "augment", "drop_neighbours"): "69d61a3",
    ("model", "loss", "collision"): "b36150d",
}


def retire_training_options(config: dict) -> dict:
    """A checkpoint's plain config without :data:`RETIRED_TRAINING_OPTIONS` (in place; returned)."""
    for path in RETIRED_TRAINING_OPTIONS:
        node = config
        for key in path[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(path[-1], None)
    return config


def _v2_to_v3(raw: dict, where: str) -> dict:
    """Version 2 -> 3: the retired encoder options (:func:`retire_encoder_options`)."""
    meta = json.loads(raw["meta"]) if isinstance(raw["meta"], str) else raw["meta"]
    meta["config"] = retire_encoder_options(meta["config"], where)
    return {**raw, "version": 3, "meta": meta}


#: version -> the step that lifts a raw file of that version by one
STEPS = {1: _v1_to_v2, 2: _v2_to_v3}


def legacy_version(raw: dict) -> int | None:
    """The version of a pre-v2 flat file, or None when ``raw`` is not one."""
    tag = raw.get("format") if isinstance(raw, dict) else None
    if isinstance(tag, str) and tag.startswith(("flowplan-weights/", "flowplan-checkpoint/")):
        return int(tag.rsplit("/", 1)[1])
    return None


def migrate(raw: dict, version: int, current: int, where: str) -> dict:
    """Apply the steps from ``version`` to ``current`` to a raw file's dict."""
    while version < current:
        if version not in STEPS:
            raise FlowplanError(f"{where}: checkpoint version {version} cannot be migrated")
        raw = STEPS[version](raw, where)
        version = raw["version"]
    return raw
