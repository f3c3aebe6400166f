"""Shared fixtures: small synthetic scenarios built in code, tiny trained models of
every family, and the shared real files."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flowplan.data.features import FeatureConfig
from flowplan.data.preprocess import preprocess
from flowplan.data.womd import write_scenarios
from flowplan.model.config import AugmentConfig, EncoderConfig, ModelConfig, RunConfig, TrainConfig, UNetConfig
from flowplan.train.trainer import Trainer, export_weights
from flowplan.data.types import (
    Lanes,
    MapFeatures,
    Polylines,
    Ragged,
    Scenario,
    SignalStates,
    StopSigns,
    Tracks,
)

REPO = Path(__file__).resolve().parents[1]
SHARED_WOMD = REPO.parent / "shared" / "data" / "womd"

#: a model small enough to train in a second on the CPU
TINY = ModelConfig(encoder=EncoderConfig(d_model=32, layers=1, heads=2, context_dim=32),
                   unet=UNetConfig(base=16, mults=(1, 2), time_dim=16, variance_hidden=32, groups=4))
#: TINY seeing its route, without ego history, the route reference with a no-goal scale group
TINY_ROUTE = dataclasses.replace(
    TINY, encoder=dataclasses.replace(TINY.encoder, route=True, ego_history="current"),
    space=dataclasses.replace(TINY.space, kind="residual-spline", reference="route", free_goal=True))
#: the sample layout of the tiny caches
FEATURES = FeatureConfig(num_context=8, num_polylines=16)


def make_scenario(num_agents: int = 4, num_steps: int = 91, seed: int = 0, offset=(0.0, 0.0)) -> Scenario:
    """A small, valid scenario: straight-driving agents on a 2-lane road."""
    rng = np.random.default_rng(seed)
    t = np.arange(num_steps) * 0.1
    a = num_agents
    speed = rng.uniform(2, 12, a)
    lat = rng.uniform(-4, 4, a)
    start = rng.uniform(-30, 0, a)
    x = start[:, None] + speed[:, None] * t[None] + offset[0]
    y = np.broadcast_to(lat[:, None], (a, num_steps)) + offset[1]
    z = np.zeros((a, num_steps))
    xyz = np.stack([x, y, z], -1)
    size = np.broadcast_to(np.array([4.5, 1.9, 1.6], np.float32), (a, num_steps, 3)).copy()
    heading = np.zeros((a, num_steps), np.float32)
    vel = np.stack([np.broadcast_to(speed[:, None], (a, num_steps)), np.zeros((a, num_steps))], -1).astype(np.float32)
    valid = np.ones((a, num_steps), bool)
    if a > 1:
        valid[-1, :5] = False  # one agent appears late
    tracks = Tracks(np.arange(100, 100 + a, dtype=np.int64), np.array([1] * (a - 1) + [2], np.int8)[:a],
                    xyz, size, heading, vel, valid)
    xs = np.arange(-50.0, 100.0, 1.0) + offset[0]
    lane_pts = [np.stack([xs, np.full_like(xs, yy) + offset[1], np.zeros_like(xs)], 1) for yy in (-1.75, 1.75)]
    pts = np.concatenate(lane_pts)
    lanes = Lanes(np.array([1, 2], np.int64), np.array([2, 2], np.int16), pts,
                  np.array([0, len(xs), 2 * len(xs)], np.int64),
                  speed_limit_mph=np.array([25.0, 25.0], np.float32), interpolating=np.array([False, False]),
                  entry_lanes=Ragged.from_lists([[], [1]]), exit_lanes=Ragged.from_lists([[2], []]))
    edge_pts = np.concatenate([np.stack([xs, np.full_like(xs, yy) + offset[1], np.zeros_like(xs)], 1)
                               for yy in (-3.5, 3.5)])
    edges = Polylines(np.array([10, 11], np.int64), np.array([1, 1], np.int16), edge_pts,
                      np.array([0, len(xs), 2 * len(xs)], np.int64))
    line = Polylines(np.array([20], np.int64), np.array([1], np.int16),
                     np.stack([xs, np.zeros_like(xs) + offset[1], np.zeros_like(xs)], 1), np.array([0, len(xs)]))
    cw = np.array([[20, -3.5, 0], [23, -3.5, 0], [23, 3.5, 0], [20, 3.5, 0]], float) + [offset[0], offset[1], 0]
    crosswalks = Polylines(np.array([30], np.int64), np.zeros(1, np.int16), cw, np.array([0, 4], np.int64))
    stop = StopSigns(np.array([40], np.int64), np.array([[19.0 + offset[0], -3.0 + offset[1], 0.0]]),
                     Ragged.from_lists([[1]]))
    e = Polylines.empty()
    m = MapFeatures(lanes, line, edges, crosswalks, e, Polylines(np.array([50], np.int64), np.zeros(1, np.int16),
                    cw + [10, 0, 0], np.array([0, 4], np.int64)), stop)
    steps = np.arange(num_steps, dtype=np.int32)
    signals = SignalStates(steps, np.full(num_steps, 1, np.int64), np.where(steps < 40, 6, 4).astype(np.int8),
                           np.tile([[19.0 + offset[0], -1.75 + offset[1], 0.0]], (num_steps, 1)))
    return Scenario(
        scenario_id=f"synthetic-{seed}", timestamps=t, current_time_index=10, tracks=tracks, map=m,
        signals=signals, sdc_index=0, tracks_to_predict=np.array([1], np.int64),
        tracks_to_predict_difficulty=np.array([1], np.int8), objects_of_interest=np.array([100, 101], np.int64),
    )


@pytest.fixture
def scenario() -> Scenario:
    return make_scenario()


def shared_file(name: str) -> Path:
    path = SHARED_WOMD / name
    if not path.exists():
        pytest.skip(f"shared WOMD file {path} not present")
    return path


def tiny_run(method: str = "flow", steps: int = 4, **train) -> RunConfig:
    kw = dict(batch_size=4, warmup_steps=1, max_steps=steps, val_every=steps, checkpoint_every=steps,
              val_fraction=0.25) | train
    return RunConfig(model=TINY, train=TrainConfig(**kw), preset="cpu-small", method=method)


@pytest.fixture(scope="session")
def train_cache(tmp_path_factory) -> Path:
    """A cache of 12 synthetic scenes in the tiny layout."""
    root = tmp_path_factory.mktemp("train")
    write_scenarios(root / "in.tfrecord", [make_scenario(seed=i, num_agents=3 + i % 3) for i in range(12)])
    preprocess([root / "in.tfrecord"], root / "cache", FEATURES, progress=False)
    return root / "cache"


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """A tiny flow model trained for a few steps on 8 synthetic scenes: (slim checkpoint, cache, tfrecord)."""
    root = tmp_path_factory.mktemp("planner")
    write_scenarios(root / "in.tfrecord", [make_scenario(seed=i, num_agents=3 + i % 3) for i in range(8)])
    preprocess([root / "in.tfrecord"], root / "cache", FEATURES, progress=False)
    Trainer(tiny_run("flow", 4), root / "cache", root / "run", progress=False).fit()
    slim = export_weights(root / "run" / "checkpoints" / "last.pt", root / "tiny.pt")
    return slim, root / "cache", root / "in.tfrecord"



@pytest.fixture(scope="session")
def tiny_checkpoints(tiny, tmp_path_factory) -> dict[str, Path]:
    """family -> a slim checkpoint of a tiny model of that family (flow: ``tiny``'s), 2 training steps each."""
    root = tmp_path_factory.mktemp("families")
    out = {"flow": tiny[0]}
    for family in ("diffusion", "consistency", "transformer"):
        Trainer(tiny_run(family, 2), tiny[1], root / family, progress=False).fit()
        out[family] = export_weights(root / family / "checkpoints" / "last.pt", root / f"{family}.pt")
    route = dataclasses.replace(tiny_run("flow", 2), model=TINY_ROUTE)
    route = dataclasses.replace(route, train=dataclasses.replace(
        route.train, augment=AugmentConfig(perturb=0.5, goal_dropout=0.5)))
    Trainer(route, tiny[1], root / "flow-route", progress=False).fit()
    out["flow-route"] = export_weights(root / "flow-route" / "checkpoints" / "last.pt", root / "flow-route.pt")
    return out


def checkpoint_key(spec) -> str:
    """The ``tiny_checkpoints`` key of a method's checkpoint (reference planners: the flow one)."""
    if spec.family == "reference":
        return "flow"
    return "flow-route" if spec.conditioning == "route" else spec.family
