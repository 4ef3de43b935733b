"""The cloud fit head: one fit per cloud point on the stitched normals.

Its whole-cloud pass is the patch head's forward on one big patch (in chunks, with a stored
or re-queried graph), the training forward at a few rows equals the whole-cloud pass there,
it improves noisy guides on analytic shapes, refuses bad inputs, and rides in a checkpoint
(``export --cloud-fit``) through the estimator, where ``cloud_fit=false`` is the ablation.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from normalstitch.export import export_checkpoint, read_cloud_fit
from normalstitch.inference import NormalEstimator, load_model
from normalstitch.models.cloud_fit import build_cloud_fit, cloud_features, cloud_fit_at
from normalstitch.stitching.cloud_fit import cloud_fit_normals
from normalstitch.stitching.refine import refine_normals
from tests.conftest import load_script, unit_sphere_points


def _randomised(head):
    """The head with every parameter random (an untrained head has a zero correction, which
    would hide mistakes in the learned part)."""
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in head.parameters():
            p.copy_(0.3 * torch.randn(p.shape, generator=gen))
    return head


def _noisy_sphere(n: int = 3000, noise: float = 0.2, seed: int = 0):
    pts = unit_sphere_points(n, seed)
    rng = np.random.default_rng(seed + 1000)  # not the points' own stream
    guide = pts + rng.normal(0, noise, pts.shape)
    guide /= np.linalg.norm(guide, axis=1, keepdims=True)
    return pts, guide, rng.uniform(0, 1, n)


def _angles(a, b):
    return np.degrees(np.arccos(np.clip(np.abs((a * b).sum(1)), 0, 1)))


@pytest.mark.parametrize("iterations,gate", [(1, 0.08), (2, 0.08), (2, None), (3, None)])
def test_the_whole_cloud_pass_is_the_patch_forward_on_one_patch_and_the_training_rows_match(
        iterations, gate):
    pts, guide, conf = _noisy_sphere(1500)
    head = _randomised(build_cloud_fit({"k": 16, "iterations": iterations,
                                        "gate_threshold": gate}))
    points = torch.tensor(pts, dtype=torch.float32)
    feat = cloud_features(torch.tensor(conf))
    guide_t = torch.tensor(guide, dtype=torch.float32)
    _, idx = cKDTree(pts).query(pts, k=16)
    graph = torch.from_numpy(idx.astype(np.int64))
    with torch.no_grad():
        whole = head.forward_graph(points, feat, guide_t, graph, rows_per_chunk=211)["normal"]
        queried = head.forward_graph(points, feat, guide_t, lambda rows: graph[rows],
                                     rows_per_chunk=500)["normal"]
        patch = head(points[None], feat[None], guide_t[None], graph[None])["normal"][0]
        rows = torch.tensor([0, 7, 400, 1499, 3])
        at_rows = cloud_fit_at(head, points, feat, guide_t, graph, rows)
    # (batched eigen-solvers round differently in chunks of other sizes: 1e-6)
    torch.testing.assert_close(queried, whole, rtol=0, atol=1e-6)
    torch.testing.assert_close(patch, whole, rtol=0, atol=1e-6)
    # the training forward computes only what the rows depend on, and gets the same values
    torch.testing.assert_close(at_rows, whole[rows], rtol=0, atol=1e-6)


def test_the_whole_cloud_pass_runs_its_chunks_on_one_thread_workers_with_the_same_values():
    """Inference runs the chunks on a pool (``map_chunks``: one one-thread worker per torch
    thread) and gets the values of the chunks run in order, bit for bit; torch's thread count
    is restored; with autograd recording the chunks stay on the calling thread."""
    import threading

    from normalstitch.models.fit_head import map_chunks

    pts, guide, _ = _noisy_sphere(1500)
    head = _randomised(build_cloud_fit({"k": 16, "iterations": 2, "features": "network",
                                        "feature_dim": 40}))
    feat = head.project(torch.randn(1500, 40, generator=torch.Generator().manual_seed(6))).detach()
    points, guide_t = (torch.tensor(a, dtype=torch.float32) for a in (pts, guide))
    graph = torch.from_numpy(cKDTree(pts).query(pts, k=16)[1].astype(np.int64))
    chunks = [slice(i, i + 100) for i in range(0, 1500, 100)]
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        with torch.inference_mode():
            in_order = head.forward_graph(points, feat, guide_t, graph, rows_per_chunk=100,
                                          projected=True)["normal"]
        torch.set_num_threads(2)
        with torch.inference_mode():
            pooled = head.forward_graph(points, feat, guide_t, graph, rows_per_chunk=100,
                                        projected=True)["normal"]
            workers = map_chunks(lambda rows: threading.get_ident(), chunks)
        assert torch.get_num_threads() == 2
        recording = map_chunks(lambda rows: threading.get_ident(), chunks)
        with torch.inference_mode():  # a GPU's chunks stay in order too
            on_gpu = map_chunks(lambda rows: threading.get_ident(), chunks, on_cpu=False)
    finally:
        torch.set_num_threads(before)
    assert torch.equal(pooled, in_order)
    assert threading.get_ident() not in workers
    assert set(recording) == set(on_gpu) == {threading.get_ident()}


def test_network_features_wider_than_the_edge_layer_are_projected_once_and_match():
    # stitched network features (40 > hidden 32): the whole-cloud pass projects B f once per
    # point, the training rows once per row they read; both equal the per-edge projection
    pts, guide, _ = _noisy_sphere(900)
    head = _randomised(build_cloud_fit({"k": 16, "features": "network", "feature_dim": 40}))
    feat = torch.randn(900, 40, generator=torch.Generator().manual_seed(4))
    points, guide_t = (torch.tensor(a, dtype=torch.float32) for a in (pts, guide))
    graph = torch.from_numpy(cKDTree(pts).query(pts, k=16)[1].astype(np.int64))
    with torch.no_grad():
        whole = head.forward_graph(points, feat, guide_t, graph, rows_per_chunk=97)["normal"]
        patch = head(points[None], feat[None], guide_t[None], graph[None])["normal"][0]
        rows = torch.tensor([2, 850, 11])
        at_rows = cloud_fit_at(head, points, feat, guide_t, graph, rows)
        # a stitch may carry the head's projections instead of the features: the same output
        on_projected = head.forward_graph(points, head.project(feat), guide_t, graph,
                                          projected=True)["normal"]
        # and a weighted mean of projections is the projection of the weighted mean
        other, w = torch.randn_like(feat), torch.tensor([0.3, 0.7])
        mean_first = head.project(w[0] * feat + w[1] * other)
        project_first = w[0] * head.project(feat) + w[1] * head.project(other)
    assert head.projected_dim == 96
    torch.testing.assert_close(on_projected, whole, rtol=0, atol=1e-5)
    torch.testing.assert_close(mean_first, project_first, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="96 wide"):
        head.forward_graph(points, feat, guide_t, graph, projected=True)
    torch.testing.assert_close(patch, whole, rtol=0, atol=1e-5)
    torch.testing.assert_close(at_rows, whole[rows], rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="feature_dim"):
        build_cloud_fit({"features": "confidence", "feature_dim": 40})
    with pytest.raises(ValueError, match="features must be"):
        build_cloud_fit({"features": "normals"})


def test_the_training_forward_has_gradients_for_every_learned_part():
    pts, guide, conf = _noisy_sphere(800)
    head = _randomised(build_cloud_fit({"k": 16}))
    _, idx = cKDTree(pts).query(pts, k=16)
    out = cloud_fit_at(head, torch.tensor(pts, dtype=torch.float32),
                       cloud_features(torch.tensor(conf)), torch.tensor(guide, dtype=torch.float32),
                       torch.from_numpy(idx.astype(np.int64)), torch.arange(50))
    (1 - (out * torch.tensor(pts[:50], dtype=torch.float32)).sum(-1).square()).mean().backward()
    for name, p in head.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("budget", [2**25, 1000])
def test_cloud_fit_normals_corrects_noisy_guides_on_a_sphere_and_a_plane(budget):
    head = build_cloud_fit({"k": 32})  # untrained: the hand-set guided jet with its gate
    pts, guide, conf = _noisy_sphere(4000, noise=0.1)
    fitted = cloud_fit_normals(head, pts * 50.0 + 1e4, guide, conf, graph_budget=budget)
    assert fitted.dtype == np.float32 and fitted.shape == pts.shape
    np.testing.assert_allclose(np.linalg.norm(fitted, axis=1), 1.0, atol=1e-5)
    # signed like the guides, and far closer to the truth than they are
    assert ((fitted * guide).sum(1) > 0).all()
    assert _angles(fitted, pts).mean() < _angles(guide, pts).mean() / 3
    # a plane: every fit is exact
    rng = np.random.default_rng(3)
    plane = np.c_[rng.uniform(-1, 1, (3000, 2)), np.zeros(3000)]
    up = np.tile([0.0, 0.0, 1.0], (3000, 1))
    noisy = up + rng.normal(0, 0.05, up.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    flat = cloud_fit_normals(head, plane, noisy, np.ones(3000), graph_budget=budget)
    assert _angles(flat, up).max() < 0.1


def test_cloud_fit_normals_names_bad_inputs():
    head = build_cloud_fit({"k": 16})
    pts, guide, conf = _noisy_sphere(200)
    with pytest.raises(ValueError, match="same N points"):
        cloud_fit_normals(head, pts, guide[:-1], conf)
    with pytest.raises(ValueError, match="same N points"):
        cloud_fit_normals(head, pts, guide, conf[:-1])
    bad = guide.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match="finite"):
        cloud_fit_normals(head, pts, bad, conf)
    with pytest.raises(ValueError, match="16 neighbours"):
        cloud_fit_normals(head, pts[:10], guide[:10], conf[:10])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        cloud_fit_normals(head, pts[:, :2], guide, conf)
    with pytest.raises(ValueError, match="unknown keys"):
        build_cloud_fit({"k": 16, "neighbours": 3})


def _head_file(tmp_path, config=None):
    head = _randomised(build_cloud_fit(config or {"k": 16}))
    path = tmp_path / "head.pt"
    torch.save({"config": config or {"k": 16}, "state_dict": head.state_dict()}, path)
    return path, head


def test_export_attaches_the_head_and_the_estimator_runs_it_before_the_refinement(
        tiny_ckpt, tmp_path):
    path, head = _head_file(tmp_path)
    dst = tmp_path / "with_head.ckpt"
    export_checkpoint(tiny_ckpt, dst, cloud_fit=read_cloud_fit(path))
    model = load_model(dst)
    from normalstitch.models.cloud_fit import CLOUD_FIT_KEYS

    assert model.hparams.cloud_fit == {**CLOUD_FIT_KEYS, "k": 16}
    for key, value in head.state_dict().items():
        assert torch.equal(model.cloud_fit.state_dict()[key], value)
    assert not any(p.requires_grad for p in model.cloud_fit.parameters())

    pts = unit_sphere_points(1500, 4)
    on = NormalEstimator(model, patch_size=64, overlap=4)
    normals, report = on.predict(pts)
    assert report.seconds["cloud_fit"] > 0
    # the same as the head on the stitch, then the refinement: what cloud_fit=false skips
    off = NormalEstimator(model, patch_size=64, overlap=4, cloud_fit=False, refine="none")
    stitched, confidence, off_report = off.predict(pts, return_confidence=True)
    assert "cloud_fit" not in off_report.seconds
    expected, _ = refine_normals(pts, cloud_fit_normals(model.cloud_fit, pts, stitched, confidence),
                                 on.refine)
    np.testing.assert_allclose(np.abs((normals * expected).sum(1)), 1.0, atol=1e-5)
    # a checkpoint without a head: cloud_fit=false is exactly that checkpoint
    plain, _ = NormalEstimator(load_model(tiny_ckpt), patch_size=64, overlap=4).predict(pts)
    skipped, _ = NormalEstimator(model, patch_size=64, overlap=4, cloud_fit=False).predict(pts)
    np.testing.assert_array_equal(skipped, plain)
    assert not np.allclose(np.abs((normals * plain).sum(1)), 1.0, atol=1e-4)
    # evaluate's ablation column: the same pass with and without the head
    from normalstitch.evaluate import network_variants

    variants = network_variants(on, {"with": {"strategy": "mean"},
                                     "without": {"strategy": "mean", "cloud_fit": False}})
    both = on.predict_variants(pts, variants)
    np.testing.assert_array_equal(both["with"][0], normals)
    np.testing.assert_array_equal(both["without"][0], skipped)
    assert "cloud_fit" not in both["without"][1].seconds
    with pytest.raises(ValueError, match="cloud_fit must be true or false"):
        network_variants(on, {"x": {"cloud_fit": "no"}})


def test_export_refuses_a_file_that_is_not_a_cloud_fit_head(tiny_ckpt, tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"config": {"k": 16}, "state_dict": {"nope": torch.zeros(1)}}, bad)
    with pytest.raises(SystemExit, match="not a cloud fit head"):
        read_cloud_fit(bad)
    path, _ = _head_file(tmp_path)
    from normalstitch.export import main

    with pytest.raises(SystemExit, match="not a cloud fit head"):
        main([str(tiny_ckpt), str(tmp_path / "x.ckpt"), "--cloud-fit", str(bad)])
    assert not (tmp_path / "x.ckpt").exists()
    main([str(tiny_ckpt), str(tmp_path / "y.ckpt"), "--cloud-fit", str(path),
          "--set", "cloud_fit=false"])
    assert load_model(tmp_path / "y.ckpt").hparams.inference["cloud_fit"] is False


def test_the_training_script_learns_and_writes_a_file_export_reads(tmp_path):
    script = load_script("experiments/train_cloud_fit.py")
    pts, guide, conf = _noisy_sphere(2000, noise=0.15)
    dumps = tmp_path / "dumps"
    dumps.mkdir()
    # off the origin: the head gets centred coordinates, the graph must come from the file's
    rough = pts + np.random.default_rng(7).normal(0, 0.02, pts.shape)  # not an exact fit
    np.savez(dumps / "sphere.npz", points=rough + [100.0, -50.0, 20.0], normals=pts,
             stitched=guide, confidence=conf, eval_idx=np.arange(0, 2000, 7), category="none")
    cloud = script.load_cloud(dumps / "sphere.npz", 16)
    _, expected = cKDTree(rough).query(rough, k=16)
    assert (cloud["neighbours"].numpy()[:, 0] == np.arange(2000)).all()
    assert (np.sort(cloud["neighbours"].numpy(), 1) == np.sort(expected, 1)).mean() > 0.999
    out = tmp_path / "run"
    script.main(["--train", str(dumps), "--val", str(dumps), "--out", str(out), "--k", "16",
                 "--steps", "30", "--cluster", "32", "--clusters", "2", "--lr", "1e-2"])
    config, state = read_cloud_fit(out / "head_last.pt")
    assert config["k"] == 16
    import json

    log = json.loads((out / "log.json").read_text())
    assert log["steps"] == 30 and len(log["val"]) == 2
    # on the cloud it trained on, the learned weights beat the hand-set ones
    assert log["val"][-1]["mean"] < log["val"][0]["mean"]
    # training moved the learned correction off zero
    assert state["correction.weight"].abs().sum() > 0
    # on stitched network features (a dump with them): the head's width is the dump's
    features = np.random.default_rng(8).normal(size=(2000, 40)).astype(np.float16)
    np.savez(dumps / "sphere.npz", points=rough + [100.0, -50.0, 20.0], normals=pts,
             stitched=guide, confidence=conf, eval_idx=np.arange(0, 2000, 7), category="none",
             features=features)
    script.main(["--train", str(dumps), "--out", str(tmp_path / "on_features"), "--k", "16",
                 "--steps", "3", "--cluster", "32", "--clusters", "1", "--features", "network"])
    config, state = read_cloud_fit(tmp_path / "on_features" / "head_last.pt")
    assert (config["features"], config["feature_dim"]) == ("network", 40)
    assert state["point_i.weight"].shape == (32, 40)


def test_export_moves_a_patch_fit_head_onto_the_cloud(tiny_ckpt, tmp_path):
    from normalstitch.export import main

    dst = tmp_path / "fast.ckpt"
    main(["fast_fit", str(dst), "--cloud-fit-from-patch-head"])
    source, moved = load_model("fast_fit"), load_model(dst)
    assert moved.net.fit_head is None and moved.cloud_fit.reads_network
    for key, value in source.net.fit_head.state_dict().items():
        assert torch.equal(moved.cloud_fit.state_dict()[key], value), key
    for key, value in moved.net.state_dict().items():
        assert torch.equal(source.net.state_dict()[key], value), key
    pts = unit_sphere_points(3000, 5)
    normals, report = NormalEstimator(moved).predict(pts)
    assert report.seconds["cloud_fit"] > 0 and _angles(normals, pts).mean() < 5
    with pytest.raises(SystemExit, match="no patch fit head"):
        main([str(tiny_ckpt), str(tmp_path / "x.ckpt"), "--cloud-fit-from-patch-head"])
    path, _ = _head_file(tmp_path)
    with pytest.raises(SystemExit, match="exclude each other"):
        main(["fast_fit", str(tmp_path / "y.ckpt"), "--cloud-fit-from-patch-head",
              "--cloud-fit", str(path)])
    assert not (tmp_path / "x.ckpt").exists() and not (tmp_path / "y.ckpt").exists()


def _pca_predict_with_features(points, qst_points=None, fit_head=True, features=False):
    """The PCA stand-in of tests/test_tiled.py, with patch-dependent per-point features
    (the 192 a real network makes: sines of the patch coordinates)."""
    from tests.test_tiled import _pca_predict

    normals, weights = _pca_predict(points, qst_points, fit_head)
    if not features:
        return normals, weights
    freq = torch.arange(1, 65, dtype=points.dtype)
    feat = torch.sin(points.unsqueeze(-1) * freq).flatten(2)  # (B, K, 192)
    return normals, weights, feat


def test_a_head_on_network_features_rides_in_a_checkpoint_and_gets_them_stitched(
        tiny_ckpt, tmp_path, monkeypatch):
    width = load_model(tiny_ckpt).net.feature_dim
    config = {"k": 16, "features": "network", "feature_dim": width}
    path, head = _head_file(tmp_path, config)
    (tmp_path / "wrong").mkdir()
    wrong, _ = _head_file(tmp_path / "wrong", {**config, "feature_dim": width + 1})
    with pytest.raises(SystemExit, match="network makes"):
        export_checkpoint(tiny_ckpt, tmp_path / "wrong.ckpt", cloud_fit=read_cloud_fit(wrong))
    assert not (tmp_path / "wrong.ckpt").exists()
    dst = tmp_path / "with_head.ckpt"
    export_checkpoint(tiny_ckpt, dst, cloud_fit=read_cloud_fit(path))
    model = load_model(dst)
    assert model.cloud_fit.reads_network
    pts = unit_sphere_points(1500, 4)
    on = NormalEstimator(model, patch_size=64, overlap=4, refine="none")
    assert on.stitch_features
    normals, report = on.predict(pts)
    assert report.seconds["cloud_fit"] > 0 and np.isfinite(normals).all()
    # the stitch carried the projections of the features: the head on the raw features,
    # stitched apart (dump_stitched.py's hook on the network), gives the same normals
    import normalstitch.inference.estimator as estimator_module

    capture = load_script("experiments/dump_stitched.py")._FeatureCapture(model.net)
    monkeypatch.setattr(estimator_module, "PatchStitcher",
                        capture.stitcher_class(estimator_module.PatchStitcher))
    off = NormalEstimator(model, patch_size=64, overlap=4, refine="none", cloud_fit=False)
    stitched, _ = off.predict(pts)
    raw = torch.from_numpy(capture.take())
    assert raw.shape == (1500, width)
    with torch.no_grad():
        expected = cloud_fit_normals(model.cloud_fit, pts, stitched,
                                     model.cloud_fit.project(raw).numpy())
    np.testing.assert_allclose(np.abs((normals * expected).sum(1)), 1.0, atol=1e-6)
    assert not np.allclose(np.abs((normals * stitched).sum(1)), 1.0, atol=1e-4)
    # a head on network features needs them: the confidence is refused
    with pytest.raises(ValueError, match="stitched feature projections"):
        cloud_fit_normals(model.cloud_fit, pts, stitched, np.ones(1500))


def test_a_tiled_file_gets_the_head_as_the_whole_cloud_run_does(tmp_path):
    from normalstitch.inference import estimate_tiled
    from tests.test_tiled import _pca_predict

    rng = np.random.default_rng(2)
    xy = rng.uniform(0, 12, (100_000, 2))  # a wavy terrain, wide against a patch
    pts = np.c_[xy, 0.4 * np.sin(xy[:, 0]) * np.cos(0.7 * xy[:, 1])]
    pts = pts + rng.normal(scale=0.01, size=pts.shape)
    np.save(tmp_path / "cloud.npy", pts)
    model = load_model("fast_net", device="cpu")
    model.predict_patches = _pca_predict  # cheap, and still patch-dependent
    model.cloud_fit = _randomised(build_cloud_fit({"k": 16})).eval()
    with_head = NormalEstimator(model, device="cpu")
    summary = estimate_tiled(tmp_path / "cloud.npy", tmp_path / "out.npy", estimator=with_head,
                             max_points_in_memory=50_000)
    assert summary["tiles"] >= 2
    tiled = np.load(tmp_path / "out.npy")[:, 3:]
    whole, _ = with_head.predict(pts)
    without, _ = NormalEstimator(model, device="cpu", cloud_fit=False).predict(pts)
    assert (_angles(tiled, whole) < 0.1).mean() >= 0.999
    # the head changed the normals, so the agreement above is the head's, tile by tile
    assert (_angles(whole, without) > 0.5).mean() > 0.2
    # a head on network features: the tiles stitch the features' projections too
    model.predict_patches = _pca_predict_with_features
    model.cloud_fit = _randomised(build_cloud_fit(
        {"k": 16, "features": "network", "feature_dim": 192})).eval()
    on_features = NormalEstimator(model, device="cpu")
    assert on_features.stitch_features
    estimate_tiled(tmp_path / "cloud.npy", tmp_path / "out2.npy", estimator=on_features,
                   max_points_in_memory=50_000)
    tiled = np.load(tmp_path / "out2.npy")[:, 3:]
    whole_features, _ = on_features.predict(pts)
    assert (_angles(tiled, whole_features) < 0.1).mean() >= 0.999
    assert (_angles(whole_features, whole) > 0.5).mean() > 0.2
