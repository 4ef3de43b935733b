"""The wide fit head: learned weights for the refinement's wide fit on noisy regions.

The untrained head is the hand-set wide fit; its features do not depend on the frame's
in-plane axes; gradients reach every learned part and match finite differences; degenerate
neighbourhoods give finite normals; the refinement runs it only where the wide stage does
(``at=`` rows exact); ``export --wide-head`` attaches it and the estimator runs it, with
``wide_head=false`` as the ablation.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from normalstitch.export import export_checkpoint, read_wide_head
from normalstitch.inference import NormalEstimator, load_model
from normalstitch.models.wide_head import WIDE_HEAD_KEYS, WideFitHead, build_wide_head
from normalstitch.stitching.refine import refine_normals, wide_fit
from normalstitch.stitching.refine_options import RefineOptions
from tests.conftest import unit_sphere_points
from tests.test_refine import _angle_deg, _crease, _noisy_sphere, _perturb

WIDE = RefineOptions(mode="auto", gate="jet", threshold=0.08, wide_neighbours=96)


def _randomised(head: WideFitHead, seed: int = 0, scale: float = 0.5) -> WideFitHead:
    """The head with every parameter (the zero-initialised correction included) drawn at
    random, so that it is no longer the hand-set fit."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in head.parameters():
            p.copy_(scale * torch.randn(p.shape, generator=gen, dtype=p.dtype))
    return head


def _neighbourhoods(n: int = 4000, k: int = 64, rows: int = 40, noise: float = 0.03,
                    seed: int = 0):
    pts, gt = _noisy_sphere(n, noise, seed)
    guide = _perturb(gt, 15.0, seed + 1)
    at = np.random.default_rng(seed + 2).choice(n, rows, replace=False)
    _, nb = cKDTree(pts).query(pts[at], k)
    return pts, gt, guide, at, nb


@pytest.mark.parametrize("iterations", [1, 2])
def test_the_untrained_head_is_the_hand_set_wide_fit(iterations):
    pts, _, guide, at, nb = _neighbourhoods()
    head = WideFitHead(frame_neighbours=16, tau=0.3, iterations=iterations)
    got = head.fit(pts[at], pts[nb], guide[at], guide[nb])
    ref = wide_fit(pts[at], pts[nb], guide[at], guide[nb], frame_neighbours=16, tau=0.3)
    assert got.dtype == np.float32 and got.shape == (len(at), 3)
    np.testing.assert_allclose(got, ref, atol=1e-5)  # float rounding only
    # a trained-looking head changes the normals, still unit and signed to the guide
    moved = _randomised(WideFitHead(frame_neighbours=16, tau=0.3, iterations=iterations)).fit(
        pts[at], pts[nb], guide[at], guide[nb])
    assert np.abs(moved - ref).max() > 1e-3
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), 1.0, atol=1e-5)
    assert ((moved * guide[at]).sum(axis=1) > 0).all()


def test_fit_in_chunks_is_one_forward_over_all_neighbourhoods(monkeypatch):
    """fit() splits the rows into chunks (and workers): each neighbourhood's normal is what
    one forward over all of them gives, whatever the chunk size."""
    import normalstitch.models.wide_head as wide_head_module

    pts, _, guide, at, nb = _neighbourhoods(rows=50)
    head = _randomised(WideFitHead(frame_neighbours=16, tau=0.3))
    with torch.no_grad():
        whole = head(torch.from_numpy((pts[nb] - pts[at][:, None]).astype(np.float32)),
                     torch.from_numpy(guide[at].astype(np.float32)),
                     torch.from_numpy(guide[nb].astype(np.float32)))["normal"].numpy()
    for rows_per_chunk in (7, 50, 128):
        monkeypatch.setattr(wide_head_module, "_POINTS_PER_CHUNK", rows_per_chunk)
        got = head.fit(pts[at], pts[nb], guide[at], guide[nb])
        np.testing.assert_allclose(got, whole, atol=1e-5)


def test_the_features_do_not_depend_on_the_in_plane_axes():
    """Rotating the whole neighbourhood (points and normals) rotates the output with it:
    every feature is invariant, so a trained head is rotation-equivariant."""
    pts, _, guide, at, nb = _neighbourhoods(rows=20, seed=3)
    head = _randomised(WideFitHead(), seed=4)
    q, _ = np.linalg.qr(np.random.default_rng(5).standard_normal((3, 3)))
    rot = q.astype(np.float64)
    a = head.fit(pts[at], pts[nb], guide[at], guide[nb])
    b = head.fit(pts[at] @ rot.T, pts[nb] @ rot.T, guide[at] @ rot.T, guide[nb] @ rot.T)
    np.testing.assert_allclose(b, a @ rot.T, atol=2e-4)


def test_gradients_reach_every_learned_part_and_match_finite_differences():
    pts, gt, guide, at, nb = _neighbourhoods(rows=32, seed=6)
    head = _randomised(WideFitHead(), seed=7, scale=0.3)
    rel = torch.tensor(pts[nb] - pts[at][:, None], dtype=torch.float32)
    out = head(rel, torch.tensor(guide[at], dtype=torch.float32),
               torch.tensor(guide[nb], dtype=torch.float32))["normal"]
    loss = (1 - (out * torch.tensor(gt[at], dtype=torch.float32)).sum(-1).square()).mean()
    loss.backward()
    for name, p in head.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
    # float64 gradcheck of the output through the jet solve, on the correction's weights
    small = _randomised(WideFitHead(hidden=4), seed=8, scale=0.3).double()
    rel64 = rel[:3, :24].double()
    g64 = torch.tensor(guide[at][:3], dtype=torch.float64)
    n64 = torch.tensor(guide[nb][:3, :24], dtype=torch.float64)
    weight = small.correction.weight.detach().clone().requires_grad_(True)

    def normals_of(w):
        return torch.func.functional_call(small, {"correction.weight": w}, (rel64, g64, n64))["normal"]

    assert torch.autograd.gradcheck(normals_of, (weight,), eps=1e-6, atol=1e-5)


def test_degenerate_neighbourhoods_give_finite_unit_normals():
    head = _randomised(WideFitHead(frame_neighbours=8), seed=9)
    line = np.c_[np.linspace(-1, 1, 32), np.zeros(32), np.zeros(32)]
    same = np.zeros((32, 3))
    hood = np.stack([line, same])  # collinear; all at the point itself
    guide = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    near = np.repeat(guide[:, None], 32, axis=1)
    out = head.fit(np.zeros((2, 3)), hood, guide, near)
    assert np.isfinite(out).all()
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    assert head.fit(np.zeros((0, 3)), np.zeros((0, 32, 3)), np.zeros((0, 3)),
                    np.zeros((0, 32, 3))).shape == (0, 3)


def test_config_errors_name_the_setting():
    assert build_wide_head(None) is None
    assert build_wide_head({}).config == WIDE_HEAD_KEYS
    with pytest.raises(ValueError, match="unknown keys"):
        build_wide_head({"neighbours": 3})
    for kwargs, match in (({"frame_neighbours": 0}, "frame_neighbours"), ({"tau": 0}, "tau"),
                          ({"hidden": 0}, "hidden"), ({"iterations": 0}, "iterations")):
        with pytest.raises(ValueError, match=match):
            WideFitHead(**kwargs)


def test_the_refinement_runs_the_head_only_where_its_wide_stage_fits():
    """On a noisy sphere the head replaces the hand-set wide fit (the untrained head gives
    the same normals); on a clean crease, where the noise test fails, nothing changes; the
    rows of ``at`` are those of the whole cloud."""
    pts, gt = _noisy_sphere(6000, 0.05, seed=10)
    guide = _perturb(gt, 15.0, seed=11)
    hand, info = refine_normals(pts, guide, WIDE)
    assert info["wide_fraction"] > 0.9
    same, _ = refine_normals(pts, guide, WIDE, wide_head=WideFitHead(frame_neighbours=32, tau=0.3))
    np.testing.assert_allclose(same, hand, atol=1e-5)
    head = _randomised(WideFitHead(), seed=12)
    learned, learned_info = refine_normals(pts, guide, WIDE, wide_head=head)
    assert learned_info == info
    assert _angle_deg(learned, hand).max() > 0.1
    at = np.random.default_rng(13).choice(len(pts), 50, replace=False)
    part, _ = refine_normals(pts, guide, WIDE, at=at, wide_head=head)
    np.testing.assert_allclose(part[at], learned[at], atol=1e-6)
    crease, crease_gt = _crease(4000, seed=14)
    crease_guide = _perturb(crease_gt, 2.0, seed=15)
    np.testing.assert_array_equal(refine_normals(crease, crease_guide, WIDE, wide_head=head)[0],
                                  refine_normals(crease, crease_guide, WIDE)[0])


def _head_file(tmp_path, config=None):
    head = _randomised(build_wide_head(config or {}), seed=16, scale=0.2)
    path = tmp_path / "wide_head.pt"
    torch.save({"config": config or {}, "state_dict": head.state_dict(),
                "provenance": {"test": True}}, path)
    return path, head


def test_export_attaches_the_head_and_the_estimator_runs_it_in_the_wide_stage(tiny_ckpt, tmp_path):
    path, head = _head_file(tmp_path, {"hidden": 8})
    dst = tmp_path / "with_wide_head.ckpt"
    export_checkpoint(tiny_ckpt, dst, {"refine": {"mode": "auto", "gate": "jet",
                                                  "wide_neighbours": 64, "wide_threshold": 0.0}},
                      wide_head=read_wide_head(path))
    model = load_model(dst)
    assert model.hparams.wide_head == {**WIDE_HEAD_KEYS, "hidden": 8}
    for key, value in head.state_dict().items():
        assert torch.equal(model.wide_head.state_dict()[key], value)
    assert not any(p.requires_grad for p in model.wide_head.parameters())
    pts = unit_sphere_points(1500, 17) * (1 + 0.02 * np.random.default_rng(18).standard_normal(
        (1500, 1))).astype(np.float32)
    on = NormalEstimator(model, patch_size=16, overlap=4)
    assert on.wide_head is model.wide_head
    normals, report = on.predict(pts)
    assert report.wide_fraction > 0.5
    off = NormalEstimator(model, patch_size=16, overlap=4, wide_head=False)
    assert off.wide_head is None
    hand, _ = off.predict(pts)
    raw, _ = NormalEstimator(model, patch_size=16, overlap=4, refine="none").predict(pts)
    np.testing.assert_allclose(np.abs((hand * refine_normals(pts, raw, on.refine)[0]).sum(1)), 1.0,
                               atol=1e-5)
    learned, _ = refine_normals(pts, raw, on.refine, wide_head=model.wide_head)
    np.testing.assert_allclose(np.abs((normals * learned).sum(1)), 1.0, atol=1e-5)
    assert not np.allclose(np.abs((normals * hand).sum(1)), 1.0, atol=1e-4)
    with pytest.raises(ValueError, match="wide_head must be true or false"):
        NormalEstimator(model, patch_size=16, overlap=4, wide_head="no")


def test_read_wide_head_refuses_other_files(tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"config": {"hidden": 8}, "state_dict": WideFitHead(hidden=4).state_dict()}, bad)
    with pytest.raises(SystemExit, match="is not a wide fit head file"):
        read_wide_head(bad)
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(SystemExit, match="is not a wide fit head file"):
        read_wide_head(tmp_path / "junk.pt")


def test_a_file_with_a_wide_head_initialises_a_training_run_like_its_network(tiny_ckpt, tmp_path):
    """init_from a shipped file that carries a wide fit head (fast_net's, say) loads its
    network and leaves the inference-only head out, instead of refusing its keys."""
    from normalstitch.train import init_weights

    path, _ = _head_file(tmp_path)
    dst = tmp_path / "with_wide_head.ckpt"
    export_checkpoint(tiny_ckpt, dst, wide_head=read_wide_head(path))
    source = load_model(tiny_ckpt)
    fresh = type(source)(**{k: v for k, v in source.hparams.items()})
    init_weights(fresh, dst)
    for key, value in source.state_dict().items():
        assert torch.equal(fresh.state_dict()[key], value), key
    assert fresh.wide_head is None
