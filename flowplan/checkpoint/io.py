"""Read, check, migrate, write and slim checkpoints; rebuild their networks."""

from __future__ import annotations

import json
import pickle
import warnings
from dataclasses import asdict, dataclass, replace
from importlib import resources
from pathlib import Path

import torch

from flowplan import __version__
from flowplan.checkpoint.migrate import legacy_version, migrate, retire_encoder_options, retire_training_options
from flowplan.core.errors import FlowplanError
from flowplan.core.io import atomic_path
from flowplan.data.features import FeatureConfig
from flowplan.data.normalize import Normalizer
from flowplan.model.baselines import build_net as _build
from flowplan.model.config import RunConfig, dataclass_from_dict, run_config_from_dict, run_config_to_dict
from flowplan.model.flow import SceneNet

FORMAT = "flowplan-checkpoint"
VERSION = 3
#: kinds: a training run's (weights + optimiser and RNG state), an inference file, an ONNX export folder
KINDS = ("training", "weights", "onnx")
ONNX_FORMAT = "flowplan-onnx"


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint in memory. ``meta``: plain data (see :data:`META_KEYS`); ``weights``: the
    inference state dict (EMA weights for a training run; empty for an ONNX export);
    ``training``: optimiser, scheduler, scaler and RNG state of a training checkpoint, else None;
    ``source``: the file or folder it came from."""

    meta: dict
    weights: dict
    training: dict | None = None
    source: str = "<memory>"

    @property
    def kind(self) -> str:
        return self.meta["kind"]

    @property
    def run(self) -> RunConfig:
        return run_config_from_dict(self.meta["config"], f"{self.source}: config")

    @property
    def method(self) -> str:
        """The training method / network family: flow, diffusion, consistency or transformer."""
        return self.meta["config"].get("method", "flow")

    @property
    def preset(self) -> str:
        return self.meta["config"]["preset"]

    @property
    def features(self) -> FeatureConfig:
        """The sample layout the model was trained on (the planner builds its inputs with it)."""
        return dataclass_from_dict(FeatureConfig, self.meta["features"], f"{self.source}: features")

    @property
    def normalizer(self) -> Normalizer:
        return Normalizer.from_dict(self.meta["normalizer"])

    @property
    def sampler(self) -> dict | None:
        """The calibrated adaptive sampler (``flowplan calibrate --write``), or None."""
        return self.meta.get("sampler")

    @property
    def step(self) -> int | None:
        return self.meta.get("step")

    def with_meta(self, **kw) -> "Checkpoint":
        return replace(self, meta={**self.meta, **kw})

    def slim(self) -> "Checkpoint":
        """The inference part: weights and metadata, no optimiser or RNG state (~1/3 the size)."""
        return replace(self, meta={**self.meta, "kind": "weights",
                                   **{k: None for k in ("epoch", "pos") if k in self.meta}}, training=None)


#: what ``meta`` holds: kind, config (RunConfig as data), features, normalizer, step, best_val,
#: sampler, calibration, flowplan (the version that wrote it); epoch and pos for training runs
META_KEYS = ("kind", "config", "features", "normalizer", "step", "best_val", "sampler", "calibration", "flowplan")


def make_checkpoint(run: RunConfig, features: FeatureConfig, normalizer: Normalizer, weights: dict, *,
                    kind: str = "weights", training: dict | None = None, **meta) -> Checkpoint:
    """A checkpoint of a network's ``weights`` trained as ``run`` on ``features``."""
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r}: one of {', '.join(KINDS)}")
    m = {"kind": kind, "config": run_config_to_dict(run), "features": asdict(features),
         "normalizer": normalizer.to_dict(), "step": None, "best_val": None, "sampler": None, "calibration": None,
         **meta}
    return Checkpoint(json.loads(json.dumps(m)), weights, training)


# ------------------------------------------------------------------------------- names
def shipped() -> dict[str, Path]:
    """The models shipped with the package: name -> file (e.g. ``cpu-small``)."""
    root = resources.files("flowplan.weights")
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith(".pt")}


def resolve(name_or_path: str | Path) -> Path:
    """A checkpoint path from a path (file or export folder) or a shipped model's name."""
    p = Path(name_or_path)
    if p.exists():
        return p
    ships = shipped()
    if str(name_or_path) in ships:
        return ships[str(name_or_path)]
    raise FlowplanError(f"{name_or_path}: no such checkpoint (a path, or a shipped model: {', '.join(sorted(ships))})")


# ------------------------------------------------------------------------------- reading
def _torch_load(path: Path, map_location) -> dict:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "pickle protocol 4": a plain pickle, still checked
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        # torch's message: a preamble, then the unpickler's reason on a line of its own
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
        body = [ln for ln in lines[1:] if not ln.startswith(("Check the documentation", "Please file an issue"))]
        reason = next((ln for ln in body if "global" in ln.lower()), body[0] if body else "")
        if "global" in reason.lower():  # the file names a callable to run while loading: never allowed
            raise FlowplanError(f"{path}: refused: not a plain-data checkpoint, its pickle asks to run code "
                                f"({reason[:160]}); flowplan loads only tensors and plain data") from None
        raise FlowplanError(f"{path}: cannot read checkpoint (not a torch.save file of tensors and plain data, "
                            f"or corrupt: {reason[:120]})") from None
    except Exception as e:  # noqa: BLE001 -- a corrupt file makes the unpickler raise anything (IndexError, ...)
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise FlowplanError(f"{path}: cannot read checkpoint ({type(e).__name__}: {first[:200]})") from None


def load_checkpoint(name_or_path: str | Path, map_location="cpu") -> Checkpoint:
    """Read a checkpoint once: a file (any version, migrated), an ONNX export folder
    (``flowplan export``) or a shipped model's name. Never executes code from the file."""
    path = resolve(name_or_path)
    if path.is_dir():
        return _load_export(path)
    raw = _torch_load(path, map_location)
    if not isinstance(raw, dict):
        raise FlowplanError(f"{path}: not a flowplan checkpoint (a {type(raw).__name__})")
    old = legacy_version(raw)
    if old is not None:
        raw = migrate(raw, old, VERSION, str(path))
    elif raw.get("format") != FORMAT:
        raise FlowplanError(f"{path}: not a flowplan checkpoint (format {raw.get('format')!r})")
    else:
        v = raw.get("version")
        if not isinstance(v, int) or v > VERSION:
            raise FlowplanError(f"{path}: checkpoint version {v!r} is newer than this flowplan reads "
                                f"({VERSION}); upgrade flowplan")
        raw = {**raw, "meta": json.loads(raw["meta"])}
        raw = migrate(raw, v, VERSION, str(path))
    meta = raw["meta"]
    if isinstance(meta.get("config"), dict):
        retire_training_options(meta["config"])
    missing = [k for k in ("kind", "config", "features", "normalizer") if k not in meta]
    if missing:
        raise FlowplanError(f"{path}: checkpoint metadata lacks {', '.join(missing)}")
    ck = Checkpoint(meta, raw["weights"], raw.get("training"), str(path))
    ck.run  # noqa: B018 -- checks the config now, with the file's name in any error
    return ck


def _load_export(path: Path) -> Checkpoint:
    meta_path = path / "meta.json"
    if not meta_path.exists():
        raise FlowplanError(f"{path}: not an export directory (no meta.json); run `flowplan export`")
    try:
        m = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise FlowplanError(f"{meta_path}: cannot read ({e})") from None
    if m.get("format") != ONNX_FORMAT or "checkpoint_meta" not in m:
        raise FlowplanError(f"{meta_path}: not a flowplan export of this version (format {m.get('format')!r}); "
                            "export the checkpoint again")
    meta = m["checkpoint_meta"]
    meta["config"] = retire_training_options(retire_encoder_options(meta["config"], str(meta_path), "slots"))
    return Checkpoint({**meta, "kind": "onnx", "onnx": {k: v for k, v in m.items() if k != "checkpoint_meta"}}, {}, None,
                      str(path))


# ------------------------------------------------------------------------------- writing
def save_checkpoint(ck: Checkpoint, path: str | Path) -> Path:
    """Write ``ck`` atomically in the current format (metadata as a JSON string)."""
    if ck.kind == "onnx":
        raise FlowplanError(f"{ck.source}: an ONNX export folder is not saved as a checkpoint file")
    meta = {**ck.meta, "flowplan": __version__}
    body = {"format": FORMAT, "version": VERSION, "meta": json.dumps(meta), "weights": ck.weights}
    if ck.training is not None:
        body["training"] = ck.training
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(body, tmp)
    return path


def upgrade_checkpoint(src: str | Path, dst: str | Path, *, trust_pickle: bool = False) -> Path:
    """Rewrite an older checkpoint in the current format. Files that only the full pickle loader
    can read (training checkpoints of version 1 hold a numpy RNG state) need ``trust_pickle``:
    that loader runs whatever code the file names, so use it only on your own files."""
    src = Path(src)
    try:
        ck = load_checkpoint(src)
    except FlowplanError:
        if not trust_pickle:
            raise
        raw = torch.load(src, map_location="cpu", weights_only=False)  # the caller trusts this file
        old = legacy_version(raw)
        if old is None:
            raise FlowplanError(f"{src}: not a flowplan checkpoint") from None
        raw = migrate(raw, old, VERSION, str(src))
        ck = Checkpoint(raw["meta"], raw["weights"], raw.get("training"), str(src))
    return save_checkpoint(ck, dst)


# ------------------------------------------------------------------------------- networks
def build_net(ck: Checkpoint, map_location="cpu") -> SceneNet:
    """The network of a checkpoint with its inference weights, in eval mode."""
    if ck.kind == "onnx":
        raise FlowplanError(f"{ck.source}: an ONNX export has no PyTorch weights (use backend 'onnx')")
    run = ck.run
    net = _build(run.method, run.model, ck.normalizer)
    try:
        net.load_state_dict(ck.weights)
    except RuntimeError as e:
        raise FlowplanError(f"{ck.source}: weights do not fit its config ({str(e).splitlines()[0][:200]})") from None
    return net.to(map_location).eval()
