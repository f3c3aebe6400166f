"""The latency bench: the table's rows and columns, the synthetic input's layout."""

import numpy as np

from conftest import FEATURES
from flowplan.bench.latency import bench, format_table, random_sample


def test_bench_table_from_a_tiny_checkpoint(tiny):
    res = bench(checkpoint=tiny[0], backends=("torch", "onnx"), samples=2, repeats=2, warmup=1)
    assert {(r["backend"], r["samples"]) for r in res["rows"]} == {("torch", 1), ("torch", 2), ("onnx", 1),
                                                                   ("onnx", 2)}
    table = format_table(res)
    assert "| onnx | 2 |" in table and "speed-up" in table


def test_baselines_bench_on_torch_only(tiny_checkpoints):
    for family, method, want in (("diffusion", "ddpm-10", "ddpm"), ("consistency", None, "consistency"),
                                 ("transformer", None, "transformer")):
        res = bench(checkpoint=tiny_checkpoints[family], backends=("torch", "onnx"), samples=1, repeats=1, warmup=0,
                    variant=method)
        assert [r["backend"] for r in res["rows"]] == ["torch"]
        assert res["sampler"]["method"] == want and f"sampler {want}-" in format_table(res)


def test_untrained_preset_bench_runs():
    res = bench("cpu-small", backends=("torch",), samples=1, repeats=1, warmup=0)
    assert not res["trained"] and res["sampler"]["method"] == "euler" and res["rows"][0]["nfe_mean"] == 5


def test_random_sample_matches_the_feature_layout():
    s = random_sample(FEATURES)
    assert s.map_points.shape == (16, 20, 2) and s.ctx_history.shape == (8, 10, 8)


def test_bench_runs_start_with_eager_fp32():
    from flowplan.bench.latency import bench_runs

    assert bench_runs(("torch", "torch-graph", "onnx"), "bf16") == [
        ("torch", "fp32"), ("torch", "bf16"), ("torch-graph", "bf16-encoder"), ("onnx", "fp32")]
    assert bench_runs(("onnx",)) == [("torch", "fp32"), ("onnx", "fp32")]


def test_online_bench_rows_and_quality(tiny):
    from conftest import make_scenario
    from flowplan.bench.latency import ONLINE_MODES, bench_online, format_online

    modes = ONLINE_MODES[:3]
    res = bench_online([make_scenario(seed=1), make_scenario(seed=2)], checkpoint=tiny[0], ticks=6, warmup=2,
                       modes=modes)
    assert res["scenes"] == 2 and [r["mode"] for r in res["rows"]] == [m[0] for m in modes]
    cold, online, graph = res["rows"]
    assert all(np.isfinite(r["agents_ade"]) for r in res["rows"])
    # the caches change nothing but the QP's carried working set, to the solver's tolerance; the graph ~1e-6
    assert online["dev"] < 1e-5 and graph["dev"] < 1e-3
    assert abs(cold["ade"] - online["ade"]) < 1e-5 and cold["speedup"] == 1.0
    for r in res["rows"]:
        assert r["total"]["median"] <= r["total"]["p99"]
    assert "| online, torch-graph |" in format_online(res)


def test_bench_cli_times_untrained_weights_of_a_run_config(tmp_path, capsys):
    """`flowplan bench --config FILE`: the config's model (here cpu-small with kNN attention),
    its online form on a synthetic scene, untrained."""
    from conftest import make_scenario
    from flowplan.cli.main import main
    from flowplan.data.womd import write_scenarios

    cfg = tmp_path / "knn.yaml"
    cfg.write_text("preset: cpu-small\nmodel:\n  encoder: {attention: knn}\n")
    write_scenarios(tmp_path / "s.tfrecord", [make_scenario(seed=1)])
    assert main(["bench", "--config", str(cfg), "--online", str(tmp_path / "s.tfrecord"), "--ticks", "5",
                 "--samples", "1", "--backend", "torch", "--json", str(tmp_path / "b.json")]) == 0
    out = capsys.readouterr().out
    assert "seeded untrained weights, euler-5" in out
    import json

    rows = json.loads((tmp_path / "b.json").read_text())["rows"]
    assert [r["mode"] for r in rows][:2] == ["cold, eager torch", "online, eager torch"]
