"""End to end on one tiny generated network (a few seconds of SUMO)."""

import numpy as np
import pytest

pytest.importorskip("libsumo", reason="libsumo (eclipse-sumo) not installed")

from flowplan.data.sumo.generate import GenerateConfig, generate  # noqa: E402
from flowplan.data.sumo.network import NetworkSpec, build, extract_map  # noqa: E402
from flowplan.data.types import MapKind  # noqa: E402
from flowplan.data.womd import ReadSummary, read_scenarios  # noqa: E402

TINY = dict(scenarios=6, networks=("grid",), seed=3, workers=1, quota=6)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen")
    cfg = GenerateConfig(out=root / "a", cache_dir=root / "cache", **TINY)
    summary = generate(cfg, progress=False)
    return cfg, summary


def test_generates_valid_womd_scenarios(generated):
    cfg, summary = generated
    assert summary["scenarios"] == 6 and not summary["failed_jobs"]
    read = ReadSummary()
    scenarios = list(read_scenarios(cfg.out, summary=read))
    assert len(scenarios) == 6 and not read.skipped
    for s in scenarios:
        assert s.num_steps == 91 and s.current_time_index == 10
        np.testing.assert_allclose(np.diff(s.timestamps), 0.1, atol=1e-9)
        sdc = s.tracks
        assert sdc.valid[s.sdc_index].all()
        d = np.linalg.norm(sdc.xyz[:, 10, :2] - sdc.xyz[s.sdc_index, 10, :2], axis=1)
        d[s.sdc_index] = np.inf
        assert (d[sdc.valid[:, 10]] <= 10.0).any(), "an agent within 10 m at the current step"
        assert len(s.map.lanes) > 0 and len(s.map.road_edges) > 0
        # velocity agrees with the motion of the box centre (centre, not front bumper)
        v = sdc.valid[s.sdc_index]
        fd = np.diff(sdc.xyz[s.sdc_index, :, :2], axis=0) / 0.1
        mean_v = 0.5 * (sdc.velocity[s.sdc_index, 1:] + sdc.velocity[s.sdc_index, :-1])
        assert np.abs(fd - mean_v)[v[1:]].mean() < 0.5


def test_same_seed_gives_identical_bytes(generated, tmp_path):
    cfg, _ = generated
    again = GenerateConfig(out=tmp_path / "b", cache_dir=cfg.cache_dir, **TINY)
    generate(again, progress=False)
    for f in sorted(cfg.out.iterdir()):
        assert (again.out / f.name).read_bytes() == f.read_bytes(), f.name


def test_network_map_crop(generated):
    cfg, _ = generated
    spec = NetworkSpec.variant("grid", 0)
    m = extract_map(build(spec, cfg.cache_dir))
    assert {MapKind.LANE, MapKind.ROAD_LINE, MapKind.ROAD_EDGE, MapKind.CROSSWALK} <= set(m.kind.tolist())
    centre = m.points[m.offsets[0]]
    crop = m.crop(centre[:2], 40.0, np.array([1000.0, -500.0, 0.0]))
    lanes = crop.lanes
    local = lanes.points[:, :2] - np.array([1000.0, -500.0]) - centre[:2]
    assert (np.linalg.norm(local, axis=1) <= 40.0 + 1e-9).all()
    kept = set(lanes.feature_id.tolist())
    assert set(lanes.entry_lanes.values.tolist()) <= kept and set(lanes.exit_lanes.values.tolist()) <= kept
    assert len(crop.crosswalks) == 0 or (crop.crosswalks.lengths() == 4).all()
