"""The inference path: estimate_normals / NormalEstimator on good and bad clouds, load_model."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from normalstitch.data.synthetic import plane, sphere
from normalstitch.inference import (
    CheckpointError,
    NoDefaultModelError,
    NormalEstimator,
    estimate_normals,
    load_model,
)
from tests.conftest import train_tiny


@pytest.fixture(scope="session")
def tiny_model(tiny_ckpt):
    return load_model(tiny_ckpt)


@pytest.fixture(scope="module")
def ball() -> np.ndarray:
    points, _ = sphere(400, np.random.default_rng(0))
    return points.astype(np.float64)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unoriented angle between rows of two (N, 3) unit arrays, degrees."""
    cos = np.abs(np.einsum("nd,nd->n", a.astype(np.float64), b.astype(np.float64)))
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def _assert_unit(normals: np.ndarray, n: int) -> None:
    assert normals.shape == (n, 3)
    assert normals.dtype == np.float32
    assert np.isfinite(normals).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)


def test_estimate_normals_unit_float32_aligned(tiny_ckpt, ball):
    normals = estimate_normals(ball, checkpoint=tiny_ckpt, device="cpu")
    _assert_unit(normals, ball.shape[0])


def test_estimator_report(tiny_model, ball):
    normals, report = NormalEstimator(tiny_model, device="cpu").predict(ball)
    _assert_unit(normals, ball.shape[0])
    assert report.num_points == ball.shape[0] and report.num_dropped == 0
    assert report.patch_size == 16  # the checkpoint's training patch size
    assert report.overlap >= 3.0  # at least the requested r, coverage adds patches
    # the tiny checkpoint ships conf/stitch/default.yaml's refinement (not "none")
    assert set(report.seconds) == {"patches", "network", "stitching", "refine"}
    plain_normals, plain = NormalEstimator(tiny_model, device="cpu", refine="none").predict(ball)
    assert set(plain.seconds) == {"patches", "network", "stitching"}
    assert plain.refined_fraction == 0.0
    # the reported share is the share of rows the refinement actually changed (same network
    # pass: inference is deterministic)
    changed = (_angle_deg(normals, plain_normals) > 1e-3).mean()
    assert report.refined_fraction > 0.0
    assert abs(report.refined_fraction - changed) <= 2.0 / ball.shape[0]


def test_estimator_reports_the_wide_fits_share(tiny_model, ball):
    """A mapping changes only the fields it names: with a gate that refuses every point
    and a noise test that every point passes, the wide fit replaces every row, and the
    report says so."""
    _, plain = NormalEstimator(tiny_model, device="cpu").predict(ball)
    assert plain.wide_fraction == 0.0  # the tiny checkpoint's block has no wide fit
    unrefined, _ = NormalEstimator(tiny_model, device="cpu", refine="none").predict(ball)
    normals, report = NormalEstimator(
        tiny_model, device="cpu", refine={"mode": "auto", "gate": "jet", "threshold": 0.0,
                                          "wide_neighbours": 48, "wide_threshold": 0.0},
    ).predict(ball)
    assert report.refined_fraction == 0.0 and report.wide_fraction == 1.0
    assert (_angle_deg(normals, unrefined) > 1e-3).mean() > 0.5


def test_nan_and_inf_rows_dropped_with_warning_and_stay_aligned(tiny_model, ball):
    pts = ball.copy()
    bad = np.array([0, 5, 17, 399])
    pts[bad[:2]] = np.nan
    pts[bad[2], 1] = np.inf
    pts[bad[3], 0] = -np.inf
    est = NormalEstimator(tiny_model, device="cpu")
    with pytest.warns(UserWarning, match="4 of 400 points have NaN/inf"):
        normals, report = est.predict(pts)
    assert report.num_dropped == 4 and report.num_points == 400
    nan_rows = np.isnan(normals).any(axis=1)
    np.testing.assert_array_equal(np.flatnonzero(nan_rows), bad)
    assert np.isnan(normals[bad]).all()
    _assert_unit(normals[~nan_rows], 396)
    # the finite rows get exactly the normals of the cloud without the bad rows
    clean, _ = est.predict(np.delete(ball, bad, axis=0))
    np.testing.assert_array_equal(normals[~nan_rows], clean)


@pytest.mark.parametrize("n", [0, 1, 15])
def test_fewer_points_than_patch_size(tiny_model, n):
    pts = np.random.default_rng(0).normal(size=(n, 3))
    with pytest.raises(ValueError, match=f"{n} finite points, fewer than the patch size 16"):
        NormalEstimator(tiny_model, device="cpu").predict(pts)


def test_too_few_finite_points_after_dropping_nan(tiny_model, ball):
    pts = ball[:20].copy()
    pts[:10] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match="10 finite points"):
            NormalEstimator(tiny_model, device="cpu").predict(pts)


def test_identical_points_rejected(tiny_model):
    with pytest.raises(ValueError, match="coincide"):
        NormalEstimator(tiny_model, device="cpu").predict(np.full((100, 3), 2.5))


@pytest.mark.parametrize("noise, outlier", [(0.0, False), (1e-9, False), (1e-5, False),
                                            (0.0, True), (1e-6, True)])
def test_collinear_points_rejected(tiny_model, noise, outlier):
    """Also a line with 1e-5 jitter or one outlier, which lift the second singular value
    above the plain spectral test."""
    t = np.linspace(-3, 7, 300)[:, None]
    pts = t * np.array([1.0, -2.0, 0.5]) + np.array([4.0, 5.0, 6.0])
    pts += np.random.default_rng(0).normal(scale=noise, size=pts.shape)
    if outlier:
        pts[17] += np.array([0.0, 3.0, 2.0])
    with pytest.raises(ValueError, match="collinear"):
        NormalEstimator(tiny_model, device="cpu").predict(pts)


def test_a_thin_cylinder_is_not_called_collinear():
    """A pole 1 m long with a 5 mm radius has normals: the collinearity test leaves it be."""
    from normalstitch.inference import validate_cloud

    rng = np.random.default_rng(0)
    angle, height = rng.uniform(0, 2 * np.pi, 2000), rng.uniform(0, 1, 2000)
    pole = np.stack([0.005 * np.cos(angle), 0.005 * np.sin(angle), height], axis=1)
    pts, finite = validate_cloud(pole, 16)
    assert finite.all() and pts.shape == (2000, 3)


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((10, 2)), r"points must be \(N, 3\)"),
        (np.zeros(30), r"points must be \(N, 3\)"),
        (np.array([["a", "b", "c"]] * 20), "numeric"),
    ],
)
def test_malformed_arrays_rejected(tiny_model, points, match):
    with pytest.raises(ValueError, match=match):
        NormalEstimator(tiny_model, device="cpu").predict(points)


def test_planar_cloud_works(tiny_model):
    pts, _ = plane(400, np.random.default_rng(1))
    # a tilted plane with a 0.3 offset: nothing axis-aligned to lean on
    rot, _ = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))
    pts = pts.astype(np.float64) @ rot.T + 0.3
    normals, _ = NormalEstimator(tiny_model, device="cpu").predict(pts)
    # the tiny model is barely trained, so only validity is asserted, not the plane normal
    _assert_unit(normals, 400)


def test_integer_coordinates_equal_the_same_float_coordinates(tiny_model, ball):
    grid = np.round(ball * 1000)
    estimator = NormalEstimator(tiny_model, device="cpu")
    normals, _ = estimator.predict(grid.astype(np.int32))
    _assert_unit(normals, ball.shape[0])
    expected, _ = estimator.predict(grid.astype(np.float64))
    np.testing.assert_allclose(normals, expected, atol=1e-5)


@pytest.mark.parametrize("copies", [2, 40])
def test_exact_duplicates_get_normals(tiny_model, ball, copies):
    # copies=40 puts more than K=16 coincident points at one position
    pts = np.concatenate([ball, np.repeat(ball[:3], copies, axis=0)])
    normals, _ = NormalEstimator(tiny_model, device="cpu").predict(pts)
    _assert_unit(normals, pts.shape[0])


def test_duplicates_cost_nothing_and_share_their_point_normal(tiny_model, ball):
    """A sphere plus 1,000 copies of one of its points: every copy gets that point's
    normal, and the sphere's normals are exactly those of the sphere alone."""
    estimator = NormalEstimator(tiny_model, device="cpu")
    alone, _ = estimator.predict(ball)
    pts = np.concatenate([ball[:7], np.repeat(ball[5:6], 1000, axis=0), ball[7:]])
    normals, report = estimator.predict(pts)
    assert report.num_points == len(pts)
    copies = normals[7:1007]
    assert (copies == normals[5]).all()
    np.testing.assert_array_equal(np.concatenate([normals[:7], normals[1007:]]), alone)


def test_unique_rows_matches_a_dict_reference():
    from normalstitch.geometry import unique_rows
    from tests.reference import unique_rows_naive

    rng = np.random.default_rng(0)
    base = rng.normal(size=(30, 3)).astype(np.float32)
    pts = base[rng.integers(0, 30, 200)]
    pts[3] = [0.0, -0.0, 1.0]
    pts[9] = [-0.0, 0.0, 1.0]  # the same point as row 3
    keep, inverse = unique_rows(pts)
    ref_keep, ref_inverse = unique_rows_naive(pts)
    np.testing.assert_array_equal(keep, ref_keep)
    np.testing.assert_array_equal(inverse, ref_inverse)
    np.testing.assert_array_equal(pts[keep][inverse], pts)
    assert unique_rows(base) == (None, None)


@pytest.mark.parametrize(("scale", "offset"), [
    (1e3, 1e6), (1e-6, 0.0), (1e-6, 1e-3), (1e3, 0.0),
    # beyond float32's squared-distance range: scaled to unit extent in float64 first
    (1e20, 0.0), (1e20, 3e21), (1e-25, 0.0), (1e200, 0.0), (1e-200, 1e-199),
])
def test_scale_and_offset_of_input_do_not_matter(tiny_model, ball, scale, offset):
    est = NormalEstimator(tiny_model, device="cpu", seed=3)
    ref, _ = est.predict(ball)
    normals, _ = est.predict(ball * scale + offset)
    _assert_unit(normals, ball.shape[0])
    # same FPS picks and kNN (both scale-invariant) and per-patch normalisation: only
    # float32 rounding differs
    assert np.percentile(_angle_deg(normals, ref), 99) < 0.5
    assert _angle_deg(normals, ref).max() < 5.0


def test_same_seed_same_normals(tiny_model, ball):
    a, _ = NormalEstimator(tiny_model, device="cpu", seed=7).predict(ball)
    b, _ = NormalEstimator(tiny_model, device="cpu", seed=7).predict(ball)
    np.testing.assert_array_equal(a, b)


def test_same_seed_same_training_metrics_and_weights(tmp_path):
    first = train_tiny(tmp_path / "a")
    second = train_tiny(tmp_path / "b")
    other = train_tiny(tmp_path / "c", "seed=7")
    assert "val/rmse_avg" in first
    assert first["val/rmse_avg"] == second["val/rmse_avg"]
    # every metric but wall-clock timings is bit-identical
    untimed = [k for k in first if "ms_per" not in k and "seconds" not in k]
    assert {k: first[k] for k in untimed} == {k: second[k] for k in untimed}

    def weights(run: str) -> dict[str, torch.Tensor]:
        path = tmp_path / run / "checkpoints" / "last.ckpt"
        return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]

    a, b, c = weights("a"), weights("b"), weights("c")
    assert a.keys() == b.keys() == c.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)            # same seed: same weights
    assert not all(torch.equal(a[k], c[k]) for k in a)        # another seed: others
    assert first["val/rmse_avg"] != other["val/rmse_avg"]


# --- checkpoints -----------------------------------------------------------------------


def test_missing_checkpoint(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "nope.ckpt")


def test_directory_is_not_a_checkpoint(tmp_path):
    with pytest.raises(CheckpointError, match="is a directory, not a checkpoint file"):
        load_model(tmp_path)


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("damage", ["empty", "truncated", "random", "text"])
def test_corrupt_checkpoint(tiny_ckpt, tmp_path, damage):
    raw = tiny_ckpt.read_bytes()
    data = {
        "empty": b"",
        "truncated": raw[: len(raw) // 2],
        "random": np.random.default_rng(0).bytes(4096),
        "text": b"this is not a checkpoint\n",
    }[damage]
    with pytest.raises(CheckpointError, match="could not be read") as info:
        load_model(_write(tmp_path / f"{damage}.ckpt", data))
    assert str(tmp_path) in str(info.value)


def _edited(tiny_ckpt: Path, tmp_path: Path, edit) -> Path:
    ckpt = torch.load(tiny_ckpt, map_location="cpu", weights_only=False)
    edit(ckpt)
    path = tmp_path / "edited.ckpt"
    torch.save(ckpt, path)
    return path


def test_state_dict_not_matching_net_config(tiny_ckpt, tmp_path):
    def widen(ckpt):
        ckpt["hyper_parameters"]["net"]["edge_channels"] = 32

    with pytest.raises(CheckpointError, match="does not match the architecture") as info:
        load_model(_edited(tiny_ckpt, tmp_path, widen))
    assert "\n" not in str(info.value)  # one line, not a torch size-mismatch listing


def test_state_dict_with_missing_weights(tiny_ckpt, tmp_path):
    def drop_one(ckpt):
        ckpt["state_dict"].pop(next(iter(ckpt["state_dict"])))

    with pytest.raises(CheckpointError, match="does not match the architecture"):
        load_model(_edited(tiny_ckpt, tmp_path, drop_one))


def test_unknown_network_class(tiny_ckpt, tmp_path):
    def retarget(ckpt):
        ckpt["hyper_parameters"]["net"]["_target_"] = "nowhere.Net"

    with pytest.raises(CheckpointError, match="could not be turned into a model"):
        load_model(_edited(tiny_ckpt, tmp_path, retarget))


def test_foreign_lightning_checkpoint(tmp_path):
    path = tmp_path / "other.ckpt"
    torch.save(
        {"state_dict": {"layer.weight": torch.zeros(2, 2)}, "hyper_parameters": {"lr": 0.1},
         "pytorch-lightning_version": "2.6.0", "epoch": 3},
        path,
    )
    with pytest.raises(CheckpointError, match="not written by normalstitch.train"):
        load_model(path)


def test_plain_tensor_file_is_not_a_checkpoint(tmp_path):
    path = tmp_path / "weights.pt"
    torch.save({"layer.weight": torch.zeros(2)}, path)
    with pytest.raises(CheckpointError, match="not a Lightning checkpoint"):
        load_model(path)


def test_streamed_prediction_equals_the_materialised_pipeline(tiny_model, ball):
    """predict() streams patches; a reference that holds the whole (M, K) set agrees."""
    from normalstitch.geometry import build_inference_patches, normalize_patches
    from normalstitch.inference import validate_cloud
    from normalstitch.stitching import distance_weights, stitch_select

    est = NormalEstimator(tiny_model, device="cpu", batch_size=5,  # many small chunks
                          strategy="select", refine="none")
    streamed, report = est.predict(ball)
    pts, _ = validate_cloud(ball, est.patch_size)
    ps = build_inference_patches(pts, est.patch_size, overlap=est.overlap, seed=est.seed)
    local, _ = normalize_patches(pts, ps.patch_idx, ps.center_idx)
    normals, weights = tiny_model.predict_patches(torch.as_tensor(local))
    scores = weights * distance_weights(torch.as_tensor(local), est.sigma)
    ref = stitch_select(torch.as_tensor(ps.patch_idx), normals, scores, len(pts))
    assert report.num_patches == ps.num_patches
    np.testing.assert_allclose(streamed, ref.normals.numpy(), atol=1e-5)


def test_variants_share_one_network_pass_and_match_separate_estimators(tiny_model, ball):
    """predict_variants == one estimator per (strategy, refine); refine = refine_normals of
    the stitched normals on the centred cloud."""
    from normalstitch.inference import validate_cloud
    from normalstitch.stitching.refine import refine_normals
    from normalstitch.stitching.refine_options import RefineOptions

    est = NormalEstimator(tiny_model, device="cpu", strategy="mean", refine="none")
    jet = RefineOptions(mode="jet", neighbours=10)
    out = est.predict_variants(ball, {"select": ("select", RefineOptions()),
                                      "mean": ("mean", RefineOptions()),
                                      "mean+jet": ("mean", jet)})
    for name, strategy, refine in (("select", "select", "none"), ("mean", "mean", "none"),
                                   ("mean+jet", "mean", {"mode": "jet", "neighbours": 10})):
        alone, _ = NormalEstimator(tiny_model, device="cpu", strategy=strategy,
                                   refine=refine).predict(ball)
        np.testing.assert_array_equal(out[name][0], alone)
    assert not np.array_equal(out["select"][0], out["mean"][0])
    pts, _ = validate_cloud(ball, est.patch_size)
    expected, info = refine_normals(pts, out["mean"][0], jet)
    np.testing.assert_allclose(out["mean+jet"][0], expected, atol=1e-6)
    report = out["mean+jet"][1]
    assert "refine" in report.seconds and "refine" not in out["mean"][1].seconds
    assert report.refined_fraction == info["refined_fraction"] == 1.0
    # the network ran once: every variant reports the same network time
    assert len({r.seconds["network"] for _, r in out.values()}) == 1


def test_refine_defaults_come_from_the_checkpoint_and_names_override_one_field(tiny_model):
    saved = tiny_model.hparams.inference["refine"]
    est = NormalEstimator(tiny_model, device="cpu")
    assert est.refine.mode == saved["mode"] and est.refine.threshold == saved["threshold"]
    est = NormalEstimator(tiny_model, device="cpu", refine={"threshold": 0.5})
    assert est.refine.threshold == 0.5 and est.refine.mode == saved["mode"]
    assert NormalEstimator(tiny_model, device="cpu", refine="plane").refine.mode == "plane"
    with pytest.raises(ValueError, match="refine.mode"):
        NormalEstimator(tiny_model, device="cpu", refine="spline")


def test_qst_subsample_and_precision_options(tiny_model, ball):
    full, _ = NormalEstimator(tiny_model, device="cpu").predict(ball)
    all_points, _ = NormalEstimator(tiny_model, device="cpu", qst_points=0).predict(ball)
    np.testing.assert_array_equal(full, all_points)  # 0 = every patch point
    sub = NormalEstimator(tiny_model, device="cpu", qst_points=4)
    fewer, _ = sub.predict(ball)
    _assert_unit(fewer, ball.shape[0])
    assert tiny_model.net.qst.num_points is None  # the subsample is not left behind
    low, _ = NormalEstimator(tiny_model, device="cpu", precision="bf16").predict(ball)
    _assert_unit(low, ball.shape[0])
    assert np.median(_angle_deg(low, full)) < 5.0
    auto = NormalEstimator(tiny_model, device="cpu", precision="auto").precision
    native = torch.cpu._is_avx512_bf16_supported()
    assert auto == ("bf16" if native else "32")
    with pytest.raises(ValueError, match="precision must be one of"):
        NormalEstimator(tiny_model, device="cpu", precision="fp8")
    with pytest.raises(ValueError, match="qst_points .* must be an integer >= 0"):
        NormalEstimator(tiny_model, device="cpu", qst_points=-1)


def test_export_slims_checkpoint_and_sets_inference_defaults(tiny_ckpt, tmp_path, ball):
    from normalstitch.export import main as export_main

    out = tmp_path / "pretrained" / "model.ckpt"
    prov = tmp_path / "run.yaml"
    prov.write_text("command: python -m normalstitch.train\nval_rmse_avg: 1.0\n")
    export_main([str(tiny_ckpt), str(out), "--set", "qst_points=8", "--provenance", str(prov)])
    assert out.stat().st_size < tiny_ckpt.stat().st_size  # no optimizer or loop state
    assert out.with_suffix(".yaml").read_text() == prov.read_text()
    slim = load_model(out)
    assert slim.hparams.inference["qst_points"] == 8
    est = NormalEstimator(slim, device="cpu")
    assert est.qst_points == 8
    ref, _ = NormalEstimator(load_model(tiny_ckpt), device="cpu", qst_points=8).predict(ball)
    np.testing.assert_array_equal(est.predict(ball)[0], ref)
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        export_main([str(tiny_ckpt), str(out), "--set", "lr=3"])
    # refine fields change one at a time and are validated before anything is written
    export_main([str(tiny_ckpt), str(out), "--set", "strategy=select",
                 "--set", "refine.mode=jet", "--set", "refine.tau=0.05"])
    block = load_model(out).hparams.inference
    assert block["strategy"] == "select"
    assert (block["refine"]["mode"], block["refine"]["tau"]) == ("jet", 0.05)
    assert block["refine"]["neighbours"] == load_model(tiny_ckpt).hparams.inference[
        "refine"]["neighbours"]
    before = out.read_bytes()
    with pytest.raises(SystemExit, match="refine.mode"):  # one line, no traceback
        export_main([str(tiny_ckpt), str(out), "--set", "refine.mode=spline"])
    with pytest.raises(SystemExit, match="strategy"):
        export_main([str(tiny_ckpt), str(out), "--set", "strategy=vote"])
    with pytest.raises(SystemExit, match="wide_tau"):
        export_main([str(tiny_ckpt), str(out), "--set", "refine.mode=auto", "--set",
                     "refine.wide_neighbours=64", "--set", "refine.wide_tau=0"])
    assert out.read_bytes() == before
    # every RefineOptions field is settable, the wide fit's included
    export_main([str(tiny_ckpt), str(out), "--set", "refine.wide_neighbours=64"])
    assert load_model(out).hparams.inference["refine"]["wide_neighbours"] == 64
    # an exported file exported again keeps the earlier export's record
    again = tmp_path / "again.ckpt"
    export_main([str(out), str(again), "--set", "refine.wide_tau=0.5"])
    record = torch.load(again, map_location="cpu", weights_only=True)["normalstitch_export"]
    assert record["source"] == str(out) and record["previous"]["source"] == str(tiny_ckpt)
    with pytest.raises(CheckpointError):
        export_main([str(tmp_path / "missing.ckpt"), str(out)])


# ------------------------------------------------------------------ the shipped model


def _assert_accurate_on_analytic_shapes(predict) -> None:
    """A shipped model's medians on 5,000-point sphere / plane / cylinder clouds;
    ``predict(points) -> (N, 3)`` unit normals."""
    from normalstitch.data.synthetic import cylinder

    rng = np.random.default_rng(5)
    for make, limit in ((sphere, 3.0), (plane, 1.0), (cylinder, 6.0)):
        points, gt = make(5000, rng)
        normals = predict(points)
        _assert_unit(normals, len(points))
        median = float(np.median(_angle_deg(normals, gt)))
        assert median < limit, (make.__name__, median)


def test_shipped_default_model_is_small_documented_and_accurate():
    from omegaconf import OmegaConf

    from normalstitch.inference import DEFAULT_CHECKPOINT

    assert DEFAULT_CHECKPOINT.is_file(), "the package ships src/normalstitch/pretrained/default.ckpt"
    assert DEFAULT_CHECKPOINT.stat().st_size <= 10 * 2**20
    provenance = OmegaConf.load(DEFAULT_CHECKPOINT.with_suffix(".yaml"))
    assert "normalstitch.train" in provenance.command and provenance.config.data.patch_size
    # no checkpoint: the shipped one
    _assert_accurate_on_analytic_shapes(lambda points: estimate_normals(points, device="cpu"))


@pytest.mark.parametrize("name", ["fast_net", "fast"])
def test_shipped_lean_models_run_their_lean_options(name):
    """``checkpoint="fast_net"``: the lean network (QST on 64 of 256 points, 16 EdgeConv
    neighbours) at a lower overlap, trained with exactly those options; ``"fast"``: that
    network (as fast_fit trained its head on it) with the fit head on the cloud. Small,
    documented, and as good as the default on analytic shapes (medians within the
    default's limits)."""
    from omegaconf import OmegaConf

    from normalstitch.inference import PRETRAINED_DIR

    path = PRETRAINED_DIR / f"{name}.ckpt"
    assert path.is_file(), f"the package ships src/normalstitch/pretrained/{name}.ckpt"
    assert path.stat().st_size <= 10 * 2**20
    provenance = OmegaConf.load(path.with_suffix(".yaml"))
    assert ("default_model_lean" if name == "fast_net" else "--cloud-fit-from-patch-head") in (
        provenance.command if name == "fast_net" else provenance.export)
    estimator = NormalEstimator(load_model(name), device="cpu")
    assert estimator.stitch_features == (name == "fast")
    net = estimator.model.net
    assert (estimator.qst_points, net.qst.num_points, net.qst.k) == (64, 64, 16)
    assert estimator.overlap == 8  # fast_net.yaml's `inference.overlap`

    def predict(points: np.ndarray) -> np.ndarray:
        normals, report = estimator.predict(points)
        assert report.overlap < 12
        return normals

    _assert_accurate_on_analytic_shapes(predict)


def test_every_shipped_model_has_its_provenance_and_loads_by_name():
    """The five shipped models (README.md, "The shipped models"): each ``<name>.ckpt`` has a
    ``<name>.yaml`` that names that file and the command that trained it, stays under 10 MB,
    and loads by name; the default is the fit head on v3's network (QST on all points, r=12),
    fast_fit the same head on fast_net's (QST on 64 points, r=8), fast fast_fit's head
    moved onto the cloud (a cloud fit head on the network's features, no patch head)."""
    from omegaconf import OmegaConf

    from normalstitch.inference import PRETRAINED_DIR, pretrained_names

    assert pretrained_names() == ["default", "fast", "fast_fit", "fast_net", "v3"]
    settings = {}
    for name in pretrained_names():
        path = PRETRAINED_DIR / f"{name}.ckpt"
        provenance = OmegaConf.load(path.with_suffix(".yaml"))
        assert provenance.file.split()[0] == path.name, name
        assert "normalstitch.train" in provenance.command and path.stat().st_size <= 10 * 2**20
        estimator = NormalEstimator(load_model(name), device="cpu")
        net = estimator.model.net
        settings[name] = (net.fit_head is not None, estimator.qst_points, estimator.overlap,
                          estimator.stitch_features)
    assert settings == {"default": (True, None, 12, False), "fast_fit": (True, 64, 8, False),
                        "v3": (False, None, 12, False), "fast_net": (False, 64, 8, False),
                        "fast": (False, 64, 8, True)}


def test_no_default_model_says_how_to_get_one(ball, tmp_path, monkeypatch):
    import normalstitch.inference as inference

    monkeypatch.setattr(inference.checkpoint, "DEFAULT_CHECKPOINT", tmp_path / "absent.ckpt")
    with pytest.raises(NoDefaultModelError, match="normalstitch.train") as info:
        estimate_normals(ball)
    assert "checkpoint=" in str(info.value) and "ckpt=" in str(info.value)
    assert isinstance(info.value, CheckpointError) and isinstance(info.value, ValueError)


def test_shipped_models_load_by_name(tmp_path, monkeypatch):
    """``checkpoint="default"`` is the shipped file, even with a file of that name in the
    working folder (``./default`` names that file); an unknown bare name lists what ships."""
    from normalstitch.inference import (
        DEFAULT_CHECKPOINT,
        pretrained_names,
        resolve_checkpoint,
    )

    if not DEFAULT_CHECKPOINT.is_file():
        pytest.skip("no default model ships in this tree")
    assert "default" in pretrained_names()
    assert resolve_checkpoint("default") == resolve_checkpoint(None) == DEFAULT_CHECKPOINT
    by_name, default = load_model("default"), load_model(None)
    for (k, a), (_, b) in zip(by_name.state_dict().items(), default.state_dict().items()):
        assert torch.equal(a, b), k
    monkeypatch.chdir(tmp_path)
    (tmp_path / "default").write_bytes(b"not a checkpoint")
    assert resolve_checkpoint("default") == DEFAULT_CHECKPOINT
    with pytest.raises(CheckpointError, match="could not be read"):
        load_model("./default")
    with pytest.raises(CheckpointError, match=r"neither a file nor a shipped model \(shipped: .*default"):
        load_model("no-such-model")
    # something that looks like a path is reported as a missing file, not as a name
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model("runs/no-such-model.ckpt")


@pytest.mark.data
def test_shipped_model_beats_pca_112_on_held_out_meshes():
    """The shipped model (its own stitching/refinement defaults) on meshes/val clouds it
    never saw, at 20k points (clean and medium noise of two meshes), against the best
    single-scale baseline of the benchmark table (PCA, 112 neighbours) on the same points:
    lower on average and on every clean cloud (measured 2026-12-16: 16.8 vs 19.4 on average,
    14.9 vs 20.2 on clean cow, 7.0 vs 13.5 on clean screwdriver)."""
    from normalstitch.baselines import make_baselines
    from normalstitch.data.sources import MeshSource
    from normalstitch.io import shared_data_dir
    from normalstitch.metrics import angle_errors_deg, rmse_deg

    root = shared_data_dir()
    if root is None or not (root / "meshes" / "val").is_dir():
        pytest.skip("shared data meshes/val not available (set NORMALSTITCH_SHARED_DATA)")
    shapes = MeshSource(split="val", names=["cow", "screwdriver"], num_points=20000,
                        categories=["none", "med"], eval_points=1000, seed=1042).shapes()
    (pca,) = make_baselines(methods=("pca",), scales=("medium",))
    ours, theirs = [], []
    for shape in shapes:
        gt = shape.normals[shape.eval_idx]
        pred = estimate_normals(shape.points, device="cpu")[shape.eval_idx]
        ours.append(float(rmse_deg(angle_errors_deg(pred, gt))))
        base = pca.predict(shape.points, shape.eval_idx)
        theirs.append(float(rmse_deg(angle_errors_deg(base, gt))))
        if shape.category == "none":
            assert ours[-1] < theirs[-1], (shape.name, ours[-1], theirs[-1])
    assert np.mean(ours) < np.mean(theirs) - 1.0, (ours, theirs)


@pytest.mark.parametrize("kwargs, match", [
    ({"patch_size": 0}, "patch_size must be an integer >= 2, got 0"),
    ({"patch_size": 63.7}, "patch_size must be an integer >= 2, got 63.7"),
    ({"patch_size": True}, "patch_size must be an integer >= 2, got True"),
    ({"overlap": 0}, "overlap must be a finite number > 0, got 0"),
    ({"overlap": float("inf")}, "overlap must be a finite number > 0, got inf"),
    ({"overlap": -1.0}, "overlap must be a finite number > 0"),
    ({"batch_size": 0}, "batch_size must be an integer >= 1, got 0"),
    ({"num_patches": 0}, "num_patches must be an integer >= 1, got 0"),
    ({"sigma": 0.0}, "sigma must be a finite number > 0"),
    ({"strategy": "median"}, "strategy must be one of"),
    ({"precision": "fp8"}, "precision must be one of"),
    ({"device": "bogus"}, "device='bogus' is not a torch device"),
])
def test_invalid_settings_are_refused_not_replaced(tiny_model, kwargs, match):
    """Zero, fractional, boolean and out-of-range settings raise a ValueError naming the
    argument; before, 0 became the checkpoint default and 63.7 ran as 63."""
    with pytest.raises(ValueError, match=match):
        NormalEstimator(tiny_model, **kwargs)


def test_whole_number_floats_are_integers(tiny_model):
    assert NormalEstimator(tiny_model, device="cpu", patch_size=16.0).patch_size == 16


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a torch without CUDA")
def test_cuda_on_a_cpu_only_torch_is_a_clear_error(tiny_model):
    with pytest.raises(ValueError, match="device='cuda', but this torch build has no usable CUDA"):
        NormalEstimator(tiny_model, device="cuda")


def test_bfloat16_and_half_tensors_are_accepted(tiny_model, ball):
    estimator = NormalEstimator(tiny_model, device="cpu")
    grid = torch.from_numpy(np.round(ball * 64) / 64)  # exactly representable in bf16
    expected, _ = estimator.predict(grid.double().numpy())
    for dtype in (torch.bfloat16, torch.float16):
        normals, _ = estimator.predict(grid.to(dtype))
        np.testing.assert_allclose(normals, expected, atol=1e-5)


def test_a_checkpoint_with_an_invalid_inference_block_is_named_on_load(tiny_ckpt, tmp_path):
    raw = torch.load(tiny_ckpt, map_location="cpu", weights_only=False)
    raw["hyper_parameters"]["inference"]["overlap"] = -1
    bad = tmp_path / "edited.ckpt"
    torch.save(raw, bad)
    with pytest.raises(CheckpointError, match=r"edited\.ckpt: its inference block is invalid: "
                                              r"overlap must be a finite number > 0"):
        load_model(bad)


@pytest.mark.parametrize("setting, match", [
    ("precision=fp8", "precision must be one of"),
    ("overlap=-1", "overlap must be a finite number > 0"),
    ("strategy=median", "strategy must be one of"),
    ("patch_size=0", "patch_size must be an integer >= 2"),
])
def test_export_refuses_an_unusable_inference_block(tiny_ckpt, tmp_path, setting, match):
    from normalstitch.export import main as export_main

    out = tmp_path / "slim.ckpt"
    with pytest.raises(SystemExit, match=match):
        export_main([str(tiny_ckpt), str(out), "--set", setting])
    assert not out.exists()


def test_export_with_a_missing_provenance_fails_before_writing(tiny_ckpt, tmp_path):
    from normalstitch.export import main as export_main

    out = tmp_path / "slim.ckpt"
    with pytest.raises(SystemExit, match="--provenance .*missing.yaml does not exist"):
        export_main([str(tiny_ckpt), str(out), "--provenance", str(tmp_path / "missing.yaml")])
    assert not out.exists()


def test_the_nan_rows_warning_names_the_callers_line(tiny_model, ball):
    pts = ball.copy()
    pts[4] = np.nan
    estimator = NormalEstimator(tiny_model, device="cpu")
    with pytest.warns(UserWarning, match="1 of 400 points have NaN/inf") as record:
        estimator.predict(pts)
    assert [Path(w.filename).name for w in record] == [Path(__file__).name]


# ------------------------------------------------- inputs and outputs users have (issue 18)

def test_tensor_in_tensor_out_batches_lists_and_the_top_level_estimator(tiny_model, ball):
    import normalstitch

    assert normalstitch.NormalEstimator is NormalEstimator
    estimator = normalstitch.NormalEstimator(tiny_model, device="cpu")
    expected = estimator.estimate(ball)
    assert isinstance(expected, np.ndarray) and expected.shape == ball.shape
    from_tensor = estimator.estimate(torch.from_numpy(ball))
    assert isinstance(from_tensor, torch.Tensor) and from_tensor.dtype == torch.float32
    assert from_tensor.device == torch.device("cpu")
    np.testing.assert_array_equal(from_tensor.numpy(), expected)
    other = ball[::-1].copy()
    batch = estimator.estimate(np.stack([ball, other]))
    assert batch.shape == (2, *ball.shape)
    np.testing.assert_array_equal(batch[0], expected)
    np.testing.assert_array_equal(batch[1], estimator.estimate(other))
    listed = estimator.estimate([ball, torch.from_numpy(other)])
    assert isinstance(listed, list) and isinstance(listed[1], torch.Tensor)
    np.testing.assert_array_equal(listed[1].numpy(), batch[1])
    normals, confidence = estimator.estimate(torch.from_numpy(np.stack([ball, other])),
                                             return_confidence=True)
    assert normals.shape == (2, *ball.shape) and confidence.shape == (2, ball.shape[0])


def test_confidence_is_candidate_agreement_in_unit_range(tiny_model, ball):
    estimator = NormalEstimator(tiny_model, device="cpu")
    normals, confidence, report = estimator.predict(ball, return_confidence=True)
    plain, _ = estimator.predict(ball)
    np.testing.assert_array_equal(normals, plain)  # asking for it changes nothing else
    assert confidence.shape == (ball.shape[0],) and confidence.dtype == np.float32
    assert np.isfinite(confidence).all() and (confidence >= 0).all() and (confidence <= 1).all()
    assert report.confidence is confidence
    # the same array, whatever the strategy: it describes the candidates
    _, select_conf, _ = NormalEstimator(tiny_model, device="cpu", strategy="select").predict(
        ball, return_confidence=True)
    np.testing.assert_allclose(select_conf, confidence, atol=1e-6)
    # NaN rows get NaN confidence, like their normals
    holed = ball.copy()
    holed[3] = np.nan
    with pytest.warns(UserWarning):
        _, conf_holed, _ = estimator.predict(holed, return_confidence=True)
    assert np.isnan(conf_holed[3]) and np.isfinite(np.delete(conf_holed, 3)).all()


def test_progress_reports_done_and_the_planned_total(tiny_model, ball):
    calls = []
    NormalEstimator(tiny_model, device="cpu", batch_size=8).predict(
        ball, progress=lambda done, total: calls.append((done, total)))
    planned = int(np.ceil(3.0 * ball.shape[0] / 16))  # the tiny checkpoint's r=3, K=16
    assert calls[0] == (8, planned)
    assert all(total >= planned and done <= total for done, total in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    assert calls[-1][0] == calls[-1][1]  # ends at 100 %


def test_estimate_normals_progress_bar_shows_the_total(tiny_ckpt, ball, capsys):
    estimate_normals(ball, checkpoint=tiny_ckpt, device="cpu", progress=True)
    import re

    err = capsys.readouterr().err
    assert "normalstitch" in err
    done, total = map(int, re.findall(r"(\d+)/(\d+) *\[", err)[-1])
    assert done == total >= int(np.ceil(3.0 * ball.shape[0] / 16))  # a total, reached


def test_a_patch_covering_much_of_a_small_cloud_warns_and_timings_exclude_nan_rows(tiny_model):
    from normalstitch.inference import SMALL_CLOUD_PATCH_SHARE

    points, _ = sphere(150, np.random.default_rng(1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # K=16 is 10.7 % of 150 points
        with pytest.raises(UserWarning, match=r"16-point patch covers 11 % of this 150-point"):
            NormalEstimator(tiny_model, device="cpu").predict(points)
    big, _ = sphere(int(16 / SMALL_CLOUD_PATCH_SHARE) + 1, np.random.default_rng(1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        NormalEstimator(tiny_model, device="cpu").predict(big)  # no warning
    holed = big.astype(np.float64).copy()
    holed[: len(big) // 2] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, report = NormalEstimator(tiny_model, device="cpu", patch_size=8).predict(holed)
    assert report.ms_per_usable_point == pytest.approx(
        report.ms_per_point * len(big) / (len(big) - len(big) // 2))


def test_an_open3d_cloud_comes_back_as_a_copy_with_normals(tiny_model, ball, monkeypatch):
    """A stand-in with open3d's older module path (``open3d.cpu.pybind``, 0.17's; 0.20 has
    ``open3d.pybind``) and Vector3dVector checks the adapter where open3d is not installed:
    a copy, normals set, the input untouched (tests/test_open3d.py: the real package)."""
    import sys
    import types

    fake = types.ModuleType("open3d")
    fake.utility = types.SimpleNamespace(Vector3dVector=lambda a: np.array(a, dtype=np.float64))

    class PointCloud:  # the name and module open3d's class has
        def __init__(self, points):
            self.points = points
            self.normals = np.zeros((0, 3))

    PointCloud.__module__ = "open3d.cpu.pybind.geometry"
    monkeypatch.setitem(sys.modules, "open3d", fake)
    estimator = NormalEstimator(tiny_model, device="cpu")
    cloud = PointCloud(fake.utility.Vector3dVector(ball))
    out, confidence = estimator.estimate(cloud, return_confidence=True)
    assert isinstance(out, PointCloud) and out is not cloud
    assert cloud.normals.shape == (0, 3)  # the input keeps its (absent) normals
    np.testing.assert_allclose(out.normals, estimator.estimate(ball), atol=0)
    assert confidence.shape == (ball.shape[0],)


def test_geodesic_patch_mode_reaches_the_patch_set_and_is_validated(tiny_ckpt, ball):
    from normalstitch.inference import NormalEstimator, load_model

    model = load_model(tiny_ckpt)
    plain = NormalEstimator(model, device="cpu")
    geo = NormalEstimator(model, device="cpu", patch_mode="geodesic")
    assert plain.patch_mode == "euclidean" and geo.patch_mode == "geodesic"
    normals, report = geo.predict(ball)
    assert np.isfinite(normals).all() and report.num_patches > 0
    # on a sphere the surface walk and the Euclidean ball pick nearly the same points
    base, _ = plain.predict(ball)
    agree = np.abs(np.sum(normals * base, axis=1))
    assert np.median(agree) > 0.99
    with pytest.raises(ValueError, match="patch_mode must be one of"):
        NormalEstimator(model, device="cpu", patch_mode="manifold")
