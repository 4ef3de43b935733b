"""Tests for normalstitch.data.datamodule / datasets and the conf/data group."""


import numpy as np
import pytest
import torch

from normalstitch.data.datamodule import PatchDataModule
from normalstitch.data.datasets import TrainPatchDataset
from normalstitch.data.shapes import Shape
from tests.conftest import CONF_DIR


def _sphere_shape(n: int, seed: int, name: str = "sphere") -> Shape:
    p = np.random.default_rng(seed).standard_normal((n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return Shape(name=name, category="none", points=p * 2.0, normals=p.copy(),
                 eval_idx=np.arange(min(n, 100)), base_name="sphere")


class _Source:
    def __init__(self, shapes: list[Shape]) -> None:
        self._shapes = shapes

    def shapes(self) -> list[Shape]:
        return self._shapes


def _dm(**kw) -> PatchDataModule:
    args = dict(
        train_source=_Source([_sphere_shape(600, 0), _sphere_shape(500, 1, "s1")]),
        val_source=_Source([_sphere_shape(700, 2, "v0"), _sphere_shape(400, 3, "v1")]),
        patch_size=32, num_patches=None, overlap=3.0, batch_size=16, val_batch_size=20,
        patches_per_shape=40, augment_rotation=False, num_workers=0, seed=7,
        points_per_shape=123, eval_points=10, cache_dir="/nonexistent",
    )
    args.update(kw)
    return PatchDataModule(**args)


def test_train_batches_shapes_dtypes_and_reproducible():
    dm = _dm()
    dm.setup("fit")
    loader = dm.train_dataloader()
    batches = list(loader)
    assert len(batches) == 80 // 16
    for b in batches:
        assert set(b) == {"points", "normals"}
        assert b["points"].shape == b["normals"].shape == (16, 32, 3)
        assert b["points"].dtype == b["normals"].dtype == torch.float32
        r = b["points"].norm(dim=2)
        torch.testing.assert_close(r.max(dim=1).values, torch.ones(16), atol=1e-5, rtol=0)
        # sphere: the normal of a patch point is parallel to its direction from the origin,
        # which normalisation does not rotate, so it stays a unit vector
        torch.testing.assert_close(b["normals"].norm(dim=2), torch.ones(16, 32))
    dm2 = _dm()
    dm2.setup("fit")
    torch.testing.assert_close(next(iter(dm2.train_dataloader()))["points"],
                               batches[0]["points"])
    loader.sampler.set_epoch(1)
    assert not torch.equal(next(iter(loader))["points"], batches[0]["points"])


def test_train_rotation_keeps_normals_orthogonal_to_plane():
    rng = np.random.default_rng(0)
    p = np.c_[rng.uniform(-1, 1, (800, 2)), np.zeros(800)]
    plane = Shape("plane", "none", p, np.tile([0.0, 0.0, 1.0], (800, 1)), np.arange(10), "plane")
    ds = TrainPatchDataset([plane], 24, 64, 32, augment_rotation=True, seed=0)
    b = ds[(0, 0)]
    pts, n = b["points"], b["normals"]
    # every point of the rotated patch lies in the plane through the centre orthogonal to n
    dots = torch.einsum("bkd,bkd->bk", pts - pts[:, :1], n)
    torch.testing.assert_close(dots, torch.zeros_like(dots), atol=1e-5, rtol=0)
    assert (n[:, 0, 2].abs() < 0.99).any()


def test_val_every_patch_exactly_once_and_test_falls_back_to_val():
    dm = _dm()
    dm.setup("fit")
    seen = [[] for _ in dm.val_shapes]
    for b in dm.val_dataloader():
        assert set(b) == {"points", "normals", "patch_idx", "shape_id"}
        assert b["points"].dtype == torch.float32 and b["patch_idx"].dtype == torch.int64
        assert b["shape_id"].dtype == torch.int64 and b["points"].shape[1:] == (32, 3)
        for sid, idx in zip(b["shape_id"].tolist(), b["patch_idx"]):
            seen[sid].append(idx.numpy())
            # the GT normals in the batch are those of the indexed points
        sh = dm.val_shapes[int(b["shape_id"][0])]
        np.testing.assert_array_equal(b["normals"][0].numpy(), sh.normals[b["patch_idx"][0]])
    for s, ps, got in zip(dm.val_shapes, dm.val_patch_sets, seen):
        np.testing.assert_array_equal(np.stack(got), ps.patch_idx)  # each patch once, in order
        assert np.unique(ps.patch_idx).size == len(s.points)  # complete coverage
        assert ps.overlap >= 3.0
    assert dm.eval_patch_sets("val") == {None: dm.val_patch_sets}  # the typed accessor
    dm.setup("test")
    assert dm.test_shapes is dm.val_shapes and dm.test_patch_sets is dm.val_patch_sets
    assert dm.eval_patch_sets("test") == {None: dm.val_patch_sets}
    with pytest.raises(ValueError, match="stage must be 'val' or 'test'"):
        dm.eval_patch_sets("train")
    assert sum(len(b["shape_id"]) for b in dm.test_dataloader()) == sum(
        ps.num_patches for ps in dm.val_patch_sets)


def test_several_patch_counts_serve_every_patch_once_per_set():
    dm = _dm(num_patches=24, val_num_patches=[24, 60], val_batch_size=16)
    dm.setup("fit")
    assert list(dm.val_patch_sets_by_count) == [24, 60]
    assert dm.val_patch_sets is dm.val_patch_sets_by_count[24]
    assert list(dm.eval_patch_sets("val")) == [24, 60]
    seen = {c: [[] for _ in dm.val_shapes] for c in (0, 1)}
    batches = list(dm.val_dataloader())
    for b in batches:
        assert set(b) == {"points", "normals", "patch_idx", "shape_id", "set_id"}
        assert b["set_id"].dtype == torch.int64 and b["set_id"].shape == b["shape_id"].shape
        assert len(b["set_id"]) <= 16
        for c, sid, idx in zip(b["set_id"].tolist(), b["shape_id"].tolist(), b["patch_idx"]):
            seen[c][sid].append(idx.numpy())
    # every batch samples both sets, so fast_dev_run / limit_val_batches see both counts
    assert all(set(b["set_id"].tolist()) == {0, 1} for b in batches[:-1])
    for c, count in enumerate((24, 60)):
        for s, ps, got in zip(dm.val_shapes, dm.val_patch_sets_by_count[count], seen[c]):
            assert ps.num_patches >= count  # the count's FPS centres, plus coverage patches
            np.testing.assert_array_equal(np.stack(got), ps.patch_idx)  # once, in order
            assert np.unique(ps.patch_idx).size == len(s.points)
    # batch normals are those of the indexed points of the right set
    b = batches[1]
    i = int(torch.nonzero(b["set_id"] == 1)[0])
    sh = dm.val_shapes[int(b["shape_id"][i])]
    np.testing.assert_array_equal(b["normals"][i].numpy(), sh.normals[b["patch_idx"][i]])
    dm.setup("test")
    assert dm.test_patch_sets_by_count is dm.val_patch_sets_by_count
    assert sum(len(b["set_id"]) for b in dm.test_dataloader()) == sum(
        ps.num_patches for sets in dm.val_patch_sets_by_count.values() for ps in sets)


def test_separate_test_source_gets_every_count():
    dm = _dm(val_num_patches=[20, 40], test_source=_Source([_sphere_shape(300, 5, "t0")]))
    dm.setup("test")
    assert list(dm.test_patch_sets_by_count) == [20, 40] and not dm.val_shapes
    assert dm.test_patch_sets is dm.test_patch_sets_by_count[20]
    ids = torch.cat([b["set_id"] for b in dm.test_dataloader()])
    counts = [dm.test_patch_sets_by_count[m][0].num_patches for m in (20, 40)]
    assert torch.bincount(ids).tolist() == counts


@pytest.mark.parametrize("bad", [[], [8, 8], [0], 12])
def test_bad_val_num_patches_raise(bad):
    with pytest.raises(ValueError, match="val_num_patches"):
        _dm(val_num_patches=bad)


def test_too_small_shape_is_named():
    dm = _dm(val_source=_Source([_sphere_shape(20, 0, "tiny_one")]))
    with pytest.raises(ValueError, match=r"tiny_one.*N=20.*K=32"):
        dm.setup("validate")


def test_workers_give_same_batches():
    dm0, dm2 = _dm(), _dm(num_workers=2)
    dm0.setup("fit")
    dm2.setup("fit")
    a = [b["points"] for b in dm0.train_dataloader()]
    b = [b["points"] for b in dm2.train_dataloader()]
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y)
    va = [b["patch_idx"] for b in dm2.val_dataloader()]
    vb = [b["patch_idx"] for b in dm0.val_dataloader()]
    torch.testing.assert_close(torch.cat(va), torch.cat(vb))


def _compose_data(*overrides: str):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    import normalstitch  # noqa: F401 - registers the ${ns_root:} resolver

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=list(overrides))  # a failure here is a real failure
    GlobalHydra.instance().clear()
    return cfg


@pytest.mark.parametrize("name", ["synthetic", "meshes", "mixed", "pcpnet"])
def test_data_configs_compose_and_instantiate(name):
    from hydra.utils import instantiate

    cfg = _compose_data(f"data={name}", "data.points_per_shape=321", "data.patch_size=16")
    d = cfg.data
    generated = (list(d.train_source.sources.values()) if name == "mixed"
                 else [] if name == "pcpnet" else [d.train_source])
    for part in generated:
        assert part.num_points == 321  # sources interpolate the top-level keys
        assert part.seed == d.seed and list(part.categories) == list(d.train_categories)
    val = d.val_source.sources.analytic if name == "mixed" else d.val_source
    assert val.eval_points == d.eval_points
    if name == "synthetic":
        assert set(d.train_shapes).isdisjoint(d.val_shapes)
        assert d.val_source.seed != d.train_source.seed
        assert list(d.train_source.categories) == ["none", "low", "med", "high"]
        assert len(d.val_source.categories) == 6
    if name == "meshes":  # the folder says the split (no separate split key to contradict it)
        assert d.train_source.root.endswith("/meshes/train") and "split" not in d.train_source
        assert d.val_source.root.endswith("/meshes/val") and d.val_source.seed == d.val_seed
    if name == "mixed":
        assert set(d.train_source.sources) == {"meshes", "analytic"}
        assert d.train_source.sources.analytic.shapes == d.train_shapes
        assert "box" not in d.train_shapes and "torus" not in d.train_shapes  # mesh names
        assert d.val_source.sources.meshes is None  # a preset may add meshes/val clouds
    if name == "pcpnet":  # the benchmark's own splits: never select on the test list
        lists = [d[s].list_file for s in ("train_source", "val_source", "test_source")]
        assert lists == ["trainingset_whitenoise.txt", "validationset_whitenoise.txt",
                         "testset_all.txt"]
        assert all(d[s]._target_.endswith("PCPNetSource")
                   for s in ("train_source", "val_source", "test_source"))
    dm = instantiate(d, train_source=None, val_source=None, test_source=None)
    assert isinstance(dm, PatchDataModule) and dm.patch_size == 16 and dm.overlap == d.overlap
    assert dm.val_num_patches is None and dm.val_patch_sets_by_count == {}


@pytest.mark.parametrize("data", ["synthetic", "mixed"])
def test_shape_lists_belong_to_the_data_config_not_the_scale(data):
    # a scale applied after the data group once replaced data=mixed's shape lists
    lists = {scale: _compose_data(f"data={data}", f"scale={scale}").data
             for scale in ("cpu", "tiny", "paper")}
    for key in ("train_shapes", "val_shapes", "train_categories"):
        assert len({tuple(c[key]) for c in lists.values()}) == 1, key
    assert lists["cpu"].points_per_shape != lists["paper"].points_per_shape  # sizes do change


def test_paper_scale_trains_on_the_data_that_exists_unless_told_otherwise():
    plain = _compose_data("scale=paper").data
    assert set(plain.train_source.sources) == {"meshes", "analytic"}  # data=mixed
    named = _compose_data("scale=paper", "data=pcpnet").data  # the command line wins
    assert named.train_source.list_file == "trainingset_whitenoise.txt"
    assert _compose_data().data.train_source._target_.endswith("SyntheticSource")


def test_a_split_source_can_be_swapped_on_the_command_line():
    d = _compose_data("data=meshes", "data/val_source=pcpnet",
                      "data.val_list=testset_no_noise.txt").data
    assert d.train_source._target_.endswith("MeshSource")
    assert d.val_source._target_.endswith("PCPNetSource")
    assert d.val_source.list_file == "testset_no_noise.txt"


def test_synthetic_config_end_to_end():
    from hydra.utils import instantiate

    cfg = _compose_data("data=synthetic", "data.points_per_shape=400", "data.eval_points=50",
                        "data.patch_size=16", "data.patches_per_shape=8", "data.batch_size=8",
                        "data.train_shapes=[sphere]", "data.val_shapes=[ellipsoid]",
                        "data.val_categories=[none]", "data.train_categories=[none]")
    dm = instantiate(cfg.data)
    dm.setup("fit")
    b = next(iter(dm.train_dataloader()))
    assert b["points"].shape == (8, 16, 3)
    assert len(dm.val_shapes) == 1 and dm.val_patch_sets[0].overlap >= cfg.data.overlap


def test_epoch_batch_sampler_reads_the_epoch_when_iteration_starts():
    """Lightning makes the loader's iterator before set_epoch when it resumes a run: the
    keys must follow the epoch set before the first batch, not the one at iter() time."""
    from normalstitch.data.datasets import EpochBatchSampler

    sampler = EpochBatchSampler(3)
    assert list(sampler) == [(0, 0), (0, 1), (0, 2)]
    keys = iter(sampler)
    sampler.set_epoch(4)
    assert list(keys) == [(4, 0), (4, 1), (4, 2)]
    assert len(sampler) == 3


def _categorised(category: str, seed: int) -> Shape:
    s = _sphere_shape(500, seed, f"sphere_{category}")
    return Shape(name=s.name, category=category, points=s.points, normals=s.normals,
                 eval_idx=s.eval_idx, base_name="sphere")


def test_category_weights_draw_weighted_categories_more_often():
    shapes = [_categorised("none", 0), _categorised("med", 1), _categorised("high", 2)]
    dm = _dm(train_source=_Source(shapes), patches_per_shape=10, batch_size=5,
             category_weights={"med": 2, "high": 0.25})
    dm.setup("fit")
    # round(10 * w), at least 1; categories not named weigh 1
    assert dm.patches_per_training_shape() == [10, 20, 2]
    assert len(dm.train_dataloader()) == 32 // 5
    ids = dm._train_set._epoch_plan(3)
    np.testing.assert_array_equal(np.bincount(ids, minlength=3), [10, 20, 2])
    # the plan is a permutation of the weighted ids, not sorted by shape
    assert not np.array_equal(ids, np.sort(ids))


def test_category_weights_reject_unknown_categories_and_bad_weights():
    with pytest.raises(ValueError, match=r"unknown categories \['noisy'\]"):
        _dm(category_weights={"noisy": 2})
    with pytest.raises(ValueError, match=r"data.category_weights.med must be a finite number"):
        _dm(category_weights={"med": 0})
    with pytest.raises(ValueError, match="must map categories to weights"):
        _dm(category_weights=[2, 1])


def test_train_patch_dataset_takes_one_count_per_shape():
    shapes = [_sphere_shape(400, 0), _sphere_shape(400, 1, "s1")]
    data = TrainPatchDataset(shapes, 16, [3, 9], batch_size=4, seed=1)
    assert len(data) == 12 // 4
    np.testing.assert_array_equal(np.bincount(data._epoch_plan(0)), [3, 9])
    with pytest.raises(ValueError, match=r"one per shape \(2\)"):
        TrainPatchDataset(shapes, 16, [3, 9, 1], batch_size=4)
    with pytest.raises(ValueError, match="each >= 1"):
        TrainPatchDataset(shapes, 16, [3, 0], batch_size=4)


def test_category_weights_compose_through_hydra():
    from hydra.utils import instantiate

    cfg = _compose_data("data=synthetic", "data.points_per_shape=400", "data.eval_points=50",
                        "data.patch_size=16", "data.patches_per_shape=4", "data.batch_size=4",
                        "data.train_shapes=[sphere]", "data.val_shapes=[ellipsoid]",
                        "data.val_categories=[none]", "data.train_categories=[none,med]",
                        "data.category_weights={med:3}")
    dm = instantiate(cfg.data)
    dm.setup("fit")
    assert [s.category for s in dm.train_shapes] == ["none", "med"]
    assert dm.patches_per_training_shape() == [4, 12]


def test_unknown_data_keys_are_an_error_naming_them():
    with pytest.raises(ValueError, match=r"unknown data keys \['patch_sise'\]; known: .*patch_size"):
        _dm(patch_sise=64)
    _dm(val_seed=3, test_list="x.txt")  # interpolation-only keys are accepted


def test_every_composed_data_config_instantiates_without_unknown_keys():
    """Each data config, scale and experiment preset passes only keys the datamodule knows
    (keys only: resolving the sources needs a Hydra run)."""
    import inspect
    from pathlib import Path

    from normalstitch.data.datamodule import INTERPOLATION_KEYS

    accepted = (set(inspect.signature(PatchDataModule.__init__).parameters) - {"self", "kwargs"}
                | INTERPOLATION_KEYS | {"_target_"})
    presets = sorted(p.stem for p in (Path(CONF_DIR) / "experiment").glob("*.yaml"))
    for overrides in ([["data=" + d] for d in ("synthetic", "meshes", "mixed", "pcpnet")]
                      + [["scale=" + s] for s in ("cpu", "tiny", "paper")]
                      + [["+experiment=" + e] for e in presets]):
        cfg = _compose_data(*overrides)
        assert set(cfg.data.keys()) - accepted == set(), overrides


def _validate_tiny(compose_cfg, *overrides: str):
    """Untrained tiny model (seeded), stitched validation: (callback, datamodule)."""
    import lightning as L
    from hydra.utils import instantiate

    cfg = compose_cfg("data.val_points_per_shape=2000", "data.eval_points=400", *overrides)
    L.seed_everything(0)
    dm = instantiate(cfg.data)
    model = instantiate(cfg.model)
    callback = instantiate(cfg.callbacks.stitch_eval)
    trainer = L.Trainer(accelerator="cpu", devices=1, logger=False, callbacks=[callback],
                        enable_progress_bar=False, enable_model_summary=False)
    trainer.validate(model, datamodule=dm)
    return callback, dm, trainer


@pytest.mark.parametrize("refine", ["jet", "auto"])
def test_val_scored_points_give_the_full_clouds_scores_at_the_kept_points(compose_cfg, refine):
    """data.val_scored_points cuts the patch sets to what a sample of points needs; stitching
    and refinement then give exactly the complete set's normals there, for far fewer patches."""
    mode = [f"stitch.refine.mode={refine}", "stitch.refine.threshold=10"]  # auto: gate passes
    full_cb, full_dm, _ = _validate_tiny(compose_cfg, *mode)
    raw_cb, _, _ = _validate_tiny(compose_cfg, "stitch.refine.mode=none")
    cut_cb, cut_dm, trainer = _validate_tiny(compose_cfg, *mode, "data.val_scored_points=10")
    assert len(cut_cb.last_results) == len(full_cb.last_results) == len(full_dm.val_shapes)
    for shape, cut_shape, full_set, cut_set in zip(
            full_dm.val_shapes, cut_dm.val_shapes, full_dm.val_patch_sets,
            cut_dm.val_patch_sets, strict=True):
        kept = cut_shape.eval_idx
        assert len(kept) == 10 and np.isin(kept, shape.eval_idx).all()
        assert len(np.unique(kept)) == 10
        assert cut_set.num_patches < full_set.num_patches  # (K=16 here: the support is wide)
        full, cut, raw = (cb.last_results[shape.name] for cb in (full_cb, cut_cb, raw_cb))
        np.testing.assert_array_equal(cut["eval_idx"], kept)
        np.testing.assert_allclose(cut["normals"][kept], full["normals"][kept], atol=1e-5)
        # the refinement did change these points, so the cut reproduced a refined result
        assert np.abs(raw["normals"][kept] - full["normals"][kept]).max() > 1e-3
        assert cut["rmse"] == pytest.approx(
            float(np.sqrt(np.mean(full["angles"][np.isin(full["eval_idx"], kept)] ** 2))),
            abs=1e-3)
    # most points are uncovered by design: no coverage warning, the count is still logged
    assert float(trainer.callback_metrics["val/uncovered"]) > 0
    # the test loop on the validation shapes gets the complete clouds
    cut_dm.setup("test")
    assert len(cut_dm.test_shapes[0].eval_idx) == 400
    assert cut_dm.test_patch_sets[0].num_patches == full_dm.val_patch_sets[0].num_patches


def test_val_scored_points_rejects_bad_values(compose_cfg):
    from hydra.utils import instantiate

    cfg = compose_cfg("data.val_scored_points=0")
    with pytest.raises(Exception, match="data.val_scored_points must be an integer >= 1"):
        instantiate(cfg.data)
