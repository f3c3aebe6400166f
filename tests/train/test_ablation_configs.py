"""The ablation configs of docs/closed_loop.md (benchmarks/ablation/): each is cpu-small-route
with exactly the one change its name says."""

from dataclasses import asdict
from pathlib import Path

import pytest

from flowplan.model.config import load_run_config

ROOT = Path(__file__).resolve().parents[2] / "benchmarks" / "ablation"

CHANGES = {  # file -> the (dotted) fields that differ from cpu-small-route, and their values
    "abl-noperturb": {"train.augment.perturb": 0.0},
    "abl-history": {"model.encoder.ego_history": "full"},
    "abl-noroute": {"model.encoder.route": False},
    "abl-hermite": {"model.space.reference": "hermite"},
    "abl-quarter": {},  # the same config on a quarter of the data
    "abl-double": {},  # the same config on twice the data
}


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@pytest.mark.parametrize("name", sorted(CHANGES))
def test_one_change_from_the_route_recipe(name):
    base = _flat(asdict(load_run_config("cpu-small-route")))
    cfg = _flat(asdict(load_run_config(ROOT / f"{name}.yaml")))
    diff = {k: v for k, v in cfg.items() if base[k] != v}
    assert diff == CHANGES[name]


def test_every_ablation_config_is_covered():
    assert sorted(p.stem for p in ROOT.glob("*.yaml")) == sorted(CHANGES)
