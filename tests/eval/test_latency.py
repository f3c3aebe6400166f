"""The latency bench: the table's rows and columns, the synthetic input's layout."""

from conftest import FEATURES
from flowplan.eval.latency import bench, format_table, random_sample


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
