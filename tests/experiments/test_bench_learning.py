"""The learning benchmark on small sizes: it times updates and refits and draws Fig. 5.5."""

import json


def test_bench_learning_times_updates_against_refits_and_draws_fig_5_5(tmp_path, gl_backend):
    from visnav.experiments.bench_learning import bench_learning

    r = bench_learning(tmp_path / "b.json", tmp_path, sizes=(100, 200), n_components=5, updates=2, progress=False)
    assert [row["landmarks"] for row in r["sizes"]] == [100, 200]
    for row in r["sizes"]:
        assert row["update_ms_median"] > 0 and row["refit_s_visnav"] > 0 and row["refit_s_sklearn_randomized"] > 0
        assert row["model_state_bytes"] > 0 and row["refit_gram_bytes"] == 8 * (row["landmarks"] + 20) ** 2
    fig = r["fig_5_5"]
    assert fig["started_on"] == 60  # then 9 updates of one view each
    assert min(fig["component_correlation"]) > 0.99  # the incremental components are the batch ones
    assert (tmp_path / "ikpca_vs_kpca.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "b.json").read_text())["n_components"] == 5
