"""Tests for StitchEvalCallback with a real Trainer on a tiny fake module and datamodule."""

from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import lightning as L
import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import OmegaConf
from scipy.spatial import cKDTree
from torch.utils.data import DataLoader

from normalstitch.callbacks import ModelCheckpoint as LastIsNewestCheckpoint
from normalstitch.callbacks import StitchEvalCallback

K = 16
CONF = Path(__file__).resolve().parents[1] / "conf"


@dataclass
class FakeShape:
    name: str
    category: str
    points: np.ndarray
    normals: np.ndarray
    eval_idx: np.ndarray


def sphere_shape(n: int, seed: int) -> FakeShape:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return FakeShape("sphere", "none", p.astype(np.float32), p.astype(np.float32),
                     rng.choice(n, n // 2, replace=False).astype(np.int64))  # fmt: skip


def cylinder_shape(n: int, seed: int) -> FakeShape:
    rng = np.random.default_rng(seed)
    t, h = rng.uniform(0, 2 * np.pi, n), rng.uniform(-1, 1, n)
    pts = np.stack([np.cos(t), np.sin(t), h], 1).astype(np.float32)
    nrm = np.stack([np.cos(t), np.sin(t), 0 * t], 1).astype(np.float32)
    return FakeShape("cylinder", "high", pts, nrm, np.arange(0, n, 3, dtype=np.int64))


def covering_patches(points: np.ndarray, num: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """kNN patches around random centres, plus patches at uncovered points until all are covered."""
    rng = np.random.default_rng(seed)
    tree = cKDTree(points)
    centres = list(rng.choice(len(points), num, replace=False))
    covered = np.zeros(len(points), bool)
    covered[tree.query(points[centres], k=K)[1].ravel()] = True
    while not covered.all():
        c = int(np.flatnonzero(~covered)[0])
        centres.append(c)
        covered[tree.query(points[c], k=K)[1]] = True
    centres = np.array(centres)
    return tree.query(points[centres], k=K)[1].astype(np.int64), centres


class FakeDataModule(L.LightningDataModule):
    """Two shapes; validation patches of both, shuffled together so batches mix shapes."""

    def __init__(self, batch_size: int = 8) -> None:
        super().__init__()
        self.batch_size = batch_size
        self.val_shapes = [sphere_shape(160, 0), cylinder_shape(140, 1)]
        self.test_shapes = self.val_shapes[::-1]
        self.val_items = self._items(self.val_shapes)
        self.test_items = self._items(self.test_shapes)

    @staticmethod
    def _items(shapes: list[FakeShape]) -> list[dict[str, torch.Tensor]]:
        items = []
        for sid, shape in enumerate(shapes):
            idx, centres = covering_patches(shape.points, 10, seed=sid)
            local = shape.points[idx] - shape.points[centres][:, None]
            local /= np.linalg.norm(local, axis=-1).max(1)[:, None, None]
            for m in range(len(idx)):
                items.append({"points": torch.from_numpy(local[m]),
                              "normals": torch.from_numpy(shape.normals[idx[m]]),
                              "patch_idx": torch.from_numpy(idx[m]),
                              "shape_id": torch.tensor(sid)})  # fmt: skip
        order = np.random.default_rng(0).permutation(len(items))
        return [items[i] for i in order]

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.val_items[:8], batch_size=self.batch_size)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_items, batch_size=self.batch_size)

    def test_dataloader(self) -> DataLoader:
        return DataLoader(self.test_items, batch_size=self.batch_size)


class MultiCountDataModule(FakeDataModule):
    """The same shapes with one covering patch set per count; batches mix sets and shapes."""

    COUNTS = (10, 30)

    def __init__(self, batch_size: int = 8) -> None:
        super().__init__(batch_size)
        self.val_patch_sets_by_count, self.val_items = self._sets(self.val_shapes)
        self.test_patch_sets_by_count, self.test_items = self._sets(self.test_shapes)
        self.val_patch_sets = self.val_patch_sets_by_count[self.COUNTS[0]]
        self.test_patch_sets = self.test_patch_sets_by_count[self.COUNTS[0]]

    def eval_patch_sets(self, stage: str) -> dict[int, list]:
        """The typed accessor the callback reads (PatchDataModule.eval_patch_sets)."""
        return {"val": self.val_patch_sets_by_count, "test": self.test_patch_sets_by_count}[stage]

    def _sets(self, shapes: list[FakeShape]) -> tuple[dict[int, list], list[dict]]:
        by_count, items = {}, []
        for set_id, count in enumerate(self.COUNTS):
            by_count[count] = []
            for sid, shape in enumerate(shapes):
                idx, centres = covering_patches(shape.points, count, seed=sid + 7 * set_id)
                by_count[count].append(SimpleNamespace(
                    num_patches=len(idx), overlap=idx.size / len(shape.points),
                    build_seconds=0.25 * (set_id + 1)))  # fmt: skip
                local = shape.points[idx] - shape.points[centres][:, None]
                local /= np.linalg.norm(local, axis=-1).max(1)[:, None, None]
                for m in range(len(idx)):
                    items.append({"points": torch.from_numpy(local[m]),
                                  "normals": torch.from_numpy(shape.normals[idx[m]]),
                                  "patch_idx": torch.from_numpy(idx[m]),
                                  "shape_id": torch.tensor(sid),
                                  "set_id": torch.tensor(set_id)})  # fmt: skip
        order = np.random.default_rng(1).permutation(len(items))
        return by_count, [items[i] for i in order]


class FakeModule(L.LightningModule):
    """Returns the ground truth (``mode="gt"``), flipped GT or random normals as predictions."""

    def __init__(self, mode: str = "gt") -> None:
        super().__init__()
        self.mode = mode
        self.w = torch.nn.Parameter(torch.zeros(1))

    def training_step(self, batch, batch_idx):
        return (self.w - 1).square().sum()

    def _eval(self, batch):
        normals = batch["normals"]
        weights = torch.ones(normals.shape[:2])
        if self._trainer is not None and self.trainer.sanity_checking:
            # Confidently wrong during the sanity check: leaks if the state is not cleared.
            normals = torch.nn.functional.normalize(torch.ones_like(normals), dim=-1)
            weights = weights * 100
        elif self.mode == "flipped":
            normals = -normals
        elif self.mode == "random":
            g = torch.Generator().manual_seed(int(batch["patch_idx"].sum()))
            normals = torch.nn.functional.normalize(
                torch.randn(normals.shape, generator=g), dim=-1
            )
        return {"patch_normals": normals, "patch_weights": weights,
                "patch_idx": batch["patch_idx"], "shape_id": batch["shape_id"],
                "points": batch["points"]}  # fmt: skip

    def validation_step(self, batch, batch_idx):
        return self._eval(batch)

    def test_step(self, batch, batch_idx):
        return self._eval(batch)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def make_trainer(cb, **kwargs) -> L.Trainer:
    opts = dict(max_epochs=1, limit_train_batches=1, logger=False, enable_checkpointing=False,
                enable_progress_bar=False, enable_model_summary=False, accelerator="cpu",
                num_sanity_val_steps=0)  # fmt: skip
    opts.update(kwargs)
    return L.Trainer(callbacks=[cb, *opts.pop("extra", [])], **opts)


@pytest.mark.parametrize("mode", ["gt", "flipped"])
def test_ground_truth_predictions_give_zero_rmse(mode):
    cb = StitchEvalCallback()
    trainer = make_trainer(cb)
    trainer.fit(FakeModule(mode), datamodule=FakeDataModule())
    m = trainer.callback_metrics
    for key in ("val/rmse_avg", "val/rmse/none", "val/rmse/high", "val/rmse/shape/sphere"):
        assert float(m[key]) < 1e-3, key
    assert float(m["val/pgp5_avg"]) == 1.0 and float(m["val/pgp10/high"]) == 1.0
    assert float(m["val/uncovered"]) == 0
    # one patch set: timing without suffix; no overlap without the datamodule's patch sets
    assert float(m["val/ms_per_point"]) > 0 and "val/overlap" not in m
    assert not any("@M" in k for k in m) and cb.last_results_by_count == {}
    res = cb.last_results["cylinder"]
    assert res["category"] == "high" and res["angles"].shape == (len(res["eval_idx"]),)
    shape = trainer.datamodule.val_shapes[1]
    np.testing.assert_array_equal(np.sort(res["eval_idx"]), np.sort(shape.eval_idx))
    np.testing.assert_allclose(np.abs(res["normals"]), np.abs(shape.normals), atol=1e-6)
    assert cb.last_table["average"]["num_shapes"] == 2


@pytest.mark.parametrize("mode", ["gt", "flipped"])
def test_several_patch_counts_log_suffixed_keys(mode):
    cb = StitchEvalCallback()
    dm = MultiCountDataModule()
    trainer = make_trainer(cb)
    trainer.fit(FakeModule(mode), datamodule=dm)
    m = {k: float(v) for k, v in trainer.callback_metrics.items()}
    for count in MultiCountDataModule.COUNTS:
        for key in ("rmse_avg", "rmse/none", "rmse/high", "rmse/shape/sphere"):
            assert m[f"val/{key}@M{count}"] < 1e-3, (key, count)
        for key in ("pgp5_avg", "pgp10_avg", "pgp5/none", "pgp10/high"):
            assert m[f"val/{key}@M{count}"] == 1.0
        assert m[f"val/uncovered@M{count}"] == 0
        sets = dm.val_patch_sets_by_count[count]
        assert m[f"val/overlap@M{count}"] == pytest.approx(np.mean([p.overlap for p in sets]))
        # the time row counts building the patch sets (FPS + kNN), as the paper's does
        points = sum(len(s.points) for s in dm.val_shapes)
        build_ms = 1e3 * sum(p.build_seconds for p in sets) / points
        assert m[f"val/patch_ms_per_point@M{count}"] == pytest.approx(build_ms, rel=1e-5)
        assert m[f"val/ms_per_point@M{count}"] > build_ms
    assert m["val/overlap@M30"] > m["val/overlap@M10"]
    # the first count is also logged without the suffix (the checkpoint monitor)
    for key in ("rmse_avg", "pgp5_avg", "overlap", "ms_per_point", "num_patches"):
        assert m[f"val/{key}"] == m[f"val/{key}@M10"], key
    assert set(cb.last_results_by_count) == {10, 30}
    assert cb.last_results is cb.last_results_by_count[10]
    for count, results in cb.last_results_by_count.items():
        shape = dm.val_shapes[1]
        np.testing.assert_array_equal(np.sort(results["cylinder"]["eval_idx"]),
                                      np.sort(shape.eval_idx))  # fmt: skip
        np.testing.assert_allclose(np.abs(results["cylinder"]["normals"]),
                                   np.abs(shape.normals), atol=1e-6)  # fmt: skip
        assert cb.last_table_by_count[count]["average"]["num_shapes"] == 2


def test_several_patch_counts_fast_dev_run_and_test_loop():
    cb = StitchEvalCallback(log_per_shape=False)
    trainer = L.Trainer(fast_dev_run=True, logger=False, callbacks=[cb], accelerator="cpu",
                        enable_progress_bar=False, enable_model_summary=False)  # fmt: skip
    with pytest.warns(UserWarning, match=r"M=30\): partial coverage"):
        trainer.fit(FakeModule("gt"), datamodule=MultiCountDataModule(batch_size=16))
    m = trainer.callback_metrics
    # one mixed batch holds patches of both sets
    assert float(m["val/rmse_avg@M10"]) < 1e-3 and float(m["val/rmse_avg@M30"]) < 1e-3
    trainer = make_trainer(cb)
    trainer.test(FakeModule("gt"), datamodule=MultiCountDataModule())
    m = trainer.callback_metrics
    for count in MultiCountDataModule.COUNTS:
        assert float(m[f"test/rmse_avg@M{count}"]) < 1e-3
        assert f"test/ms_per_point@M{count}" in m and f"test/overlap@M{count}" in m
    assert float(m["test/rmse_avg"]) < 1e-3
    assert not any(k.startswith("val/") for k in m)


def test_set_id_out_of_range_raises():
    cb = StitchEvalCallback()
    dm = MultiCountDataModule()
    batch = next(iter(dm.val_dataloader()))
    with pytest.raises(ValueError, match="set_id 2 out of range for 2 patch sets"):
        cb.accumulate(FakeModule("gt")._eval(batch), dm.val_shapes,
                      set_id=torch.full_like(batch["set_id"], 2), num_sets=2)  # fmt: skip


def test_random_predictions_give_large_rmse_and_category_average():
    cb = StitchEvalCallback(log_per_shape=False)
    trainer = make_trainer(cb)
    trainer.fit(FakeModule("random"), datamodule=FakeDataModule())
    m = trainer.callback_metrics
    # Uniform random directions: mean unoriented angle about 57 degrees, RMSE about 62.
    assert 45 < float(m["val/rmse_avg"]) < 75
    assert float(m["val/pgp10_avg"]) < 0.1
    expect = (float(m["val/rmse/none"]) + float(m["val/rmse/high"])) / 2
    assert float(m["val/rmse_avg"]) == pytest.approx(expect)
    assert not any(k.startswith("val/rmse/shape/") for k in m)


def test_checkpoint_monitors_rmse_avg(tmp_path):
    cb = StitchEvalCallback()
    ckpt = ModelCheckpoint(dirpath=tmp_path, monitor="val/rmse_avg", mode="min", save_top_k=1,
                           save_last=True, filename="epoch{epoch:03d}-rmse{val/rmse_avg:.2f}",
                           auto_insert_metric_name=False)  # fmt: skip
    trainer = make_trainer(cb, max_epochs=2, enable_checkpointing=True, extra=[ckpt])
    trainer.fit(FakeModule("random"), datamodule=FakeDataModule())
    assert ckpt.best_model_score is not None and math.isfinite(float(ckpt.best_model_score))
    best = Path(ckpt.best_model_path).name
    assert best.startswith("epoch00") and f"rmse{float(ckpt.best_model_score):.2f}" in best
    assert (tmp_path / "last.ckpt").is_file()


class WorseningModule(FakeModule):
    """Its monitor gets worse every epoch: only epoch 0 is ever the best."""

    def validation_step(self, batch, batch_idx):
        self.log("val/rmse_avg", 10.0 + self.current_epoch)


@pytest.mark.parametrize("with_validation", [True, False])
def test_last_checkpoint_is_the_newest_state_even_when_the_monitor_got_worse(tmp_path,
                                                                             with_validation):
    """The package's ModelCheckpoint (what conf/callbacks/default.yaml builds): last.ckpt
    holds the final epoch although only epoch 0 was the best (Lightning 2.6's own keeps
    last.ckpt at the best epoch then), so a resume continues where the run stopped; the
    top-k file is still the best one. Without validation it is written at each epoch's end."""
    ckpt = LastIsNewestCheckpoint(dirpath=tmp_path, monitor="val/rmse_avg", mode="min",
                                  save_top_k=1, save_last=True, enable_version_counter=False,
                                  filename="epoch{epoch:03d}", auto_insert_metric_name=False)
    limits = {} if with_validation else {"limit_val_batches": 0}
    trainer = make_trainer(L.Callback(), max_epochs=3,
                           enable_checkpointing=True, extra=[ckpt], **limits)
    trainer.fit(WorseningModule(), datamodule=FakeDataModule())
    last = torch.load(tmp_path / "last.ckpt", map_location="cpu", weights_only=False)
    assert (last["epoch"], last["global_step"]) == (2, trainer.global_step)
    if with_validation:
        assert Path(ckpt.best_model_path).name == "epoch000.ckpt"
        assert float(ckpt.best_model_score) == 10.0


def test_fast_dev_run_and_sanity_check_evaluate_covered_points_only():
    cb = StitchEvalCallback()
    trainer = L.Trainer(fast_dev_run=True, logger=False, callbacks=[cb], accelerator="cpu",
                        enable_progress_bar=False, enable_model_summary=False)  # fmt: skip
    with pytest.warns(UserWarning, match="partial coverage"):
        trainer.fit(FakeModule("gt"), datamodule=FakeDataModule())
    m = trainer.callback_metrics
    assert float(m["val/rmse_avg"]) < 1e-3
    assert float(m["val/uncovered"]) > 0
    seen = sum(len(r["eval_idx"]) for r in cb.last_results.values())
    total = sum(len(s.eval_idx) for s in trainer.datamodule.val_shapes)
    assert 0 < seen < total
    for r in cb.last_results.values():
        assert r["covered"][r["eval_idx"]].all()


def test_sanity_check_state_is_cleared_before_the_epoch():
    cb = StitchEvalCallback()
    trainer = make_trainer(cb, num_sanity_val_steps=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # sanity-check partial coverage is quiet
        warnings.filterwarnings("ignore", message=".*(workers|GPU|log_every_n_steps).*")
        trainer.fit(FakeModule("gt"), datamodule=FakeDataModule())
    assert float(trainer.callback_metrics["val/uncovered"]) == 0
    assert float(trainer.callback_metrics["val/rmse_avg"]) < 1e-3
    total = sum(len(s.eval_idx) for s in trainer.datamodule.val_shapes)
    assert sum(len(r["eval_idx"]) for r in cb.last_results.values()) == total


def test_test_loop_logs_test_keys():
    cb = StitchEvalCallback()
    trainer = make_trainer(cb)
    trainer.test(FakeModule("gt"), datamodule=FakeDataModule())
    m = trainer.callback_metrics
    assert float(m["test/rmse_avg"]) < 1e-3 and "test/pgp5/high" in m
    assert not any(k.startswith("val/") for k in m)


def test_mean_strategy_recovers_ground_truth():
    cb = StitchEvalCallback(strategy="mean", sigma=0.3)
    trainer = make_trainer(cb)
    trainer.fit(FakeModule("flipped"), datamodule=FakeDataModule())
    assert float(trainer.callback_metrics["val/rmse_avg"]) < 1e-2


def test_state_is_reset_between_epochs():
    cb = StitchEvalCallback()
    dm = FakeDataModule()
    cb.accumulate(FakeModule("random")._eval(next(iter(dm.val_dataloader()))), dm.val_shapes)
    cb.on_validation_epoch_start(None, None)
    assert cb._stitchers == {}


def test_bad_outputs_raise():
    cb = StitchEvalCallback()
    shapes = FakeDataModule().val_shapes
    with pytest.raises(ValueError, match="lacks"):
        cb.accumulate({"patch_normals": torch.zeros(1, K, 3)}, shapes)
    with pytest.raises(ValueError, match="return a dict"):
        cb.accumulate(None, shapes)
    out = {"patch_normals": torch.zeros(2, K, 3), "patch_weights": torch.ones(2, K),
           "patch_idx": torch.zeros(2, K, dtype=torch.int64), "points": torch.zeros(2, K, 3),
           "shape_id": torch.tensor([0, 5])}  # fmt: skip
    with pytest.raises(ValueError, match="shape_id 5 out of range for 2"):
        cb.accumulate(out, shapes)
    with pytest.raises(ValueError, match="strategy"):
        StitchEvalCallback(strategy="vote")


def test_default_callbacks_config_instantiates():
    cfg = OmegaConf.load(CONF / "callbacks" / "default.yaml")
    stitch = OmegaConf.load(CONF / "stitch" / "default.yaml")
    cfg = OmegaConf.merge(
        {"paths": {"output_dir": "/tmp/x"}, "monitor": "val/rmse_avg", "stitch": stitch,
         "cb": cfg}
    ).cb
    built = {name: instantiate(node) for name, node in cfg.items()}
    assert isinstance(built["stitch_eval"], StitchEvalCallback)
    # the callback takes the one stitch node: what the checkpoint ships is what is validated
    cb = built["stitch_eval"]
    assert (cb.sigma, cb.strategy, cb.refine.mode) == (stitch.sigma, stitch.strategy,
                                                       stitch.refine.mode)
    assert cb.refine.threshold == stitch.refine.threshold
    assert isinstance(built["model_checkpoint"], LastIsNewestCheckpoint)
    assert built["model_checkpoint"].monitor == "val/rmse_avg"
    assert built["model_checkpoint"].dirpath.endswith("/tmp/x/checkpoints")


class ThreadCollective:
    """all_gather across threads (one per fake rank), called in the same order by each."""

    def __init__(self, world: int) -> None:
        self.world = world
        self.barrier = threading.Barrier(world)
        self.slots: dict[int, list] = {}
        self.calls = [0] * world

    def strategy(self, rank: int) -> SimpleNamespace:
        def all_gather(t: torch.Tensor) -> torch.Tensor:
            n = self.calls[rank]
            self.calls[rank] += 1
            self.slots.setdefault(n, [None] * self.world)[rank] = t.clone()
            self.barrier.wait()
            return torch.stack(self.slots[n])

        return SimpleNamespace(all_gather=all_gather)


def test_ddp_merge_gives_every_rank_the_full_result():
    dm = FakeDataModule()
    batches = list(dm.val_dataloader())
    module = FakeModule("gt")
    world = 2
    coll = ThreadCollective(world)
    cbs = [StitchEvalCallback() for _ in range(world)]
    logged: list[dict[str, float]] = [{} for _ in range(world)]
    errors: list[BaseException] = []

    def run(rank: int) -> None:
        try:
            _run(rank)
        except BaseException as exc:  # surfaced below; a thread would swallow it
            errors.append(exc)
            coll.barrier.abort()

    def _run(rank: int) -> None:
        for b in batches[rank::world]:  # a DistributedSampler-like split of the patches
            cbs[rank].accumulate(module._eval(b), dm.val_shapes)
        trainer = SimpleNamespace(world_size=world, global_rank=rank, datamodule=dm,
                                  sanity_checking=False, strategy=coll.strategy(rank))  # fmt: skip
        pl = SimpleNamespace(device=torch.device("cpu"),
                             log=lambda k, v, **kw: logged[rank].__setitem__(k, v))  # fmt: skip
        cbs[rank]._finish(trainer, pl, "val")

    threads = [threading.Thread(target=run, args=(r,)) for r in range(world)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    if errors:
        raise errors[0]
    for rank in range(world):
        assert logged[rank]["val/uncovered"] == 0  # each rank alone covers about half
        assert logged[rank]["val/rmse_avg"] < 1e-3
    assert logged[0] == logged[1]


def _disagreeing_candidates(n: int = 240, k: int = 4, seed: int = 0):
    """A sphere whose every point gets exactly three candidates (three rounds of patches,
    each round a permutation of the cloud): the truth tilted +30 degrees, -30 degrees
    (a symmetric pair about it) and the truth itself. Local points are zeros, so every
    distance weight is 1 and the scores are the expert weights alone."""
    rng = np.random.default_rng(seed)
    shape = sphere_shape(n, seed)
    gt = shape.normals.astype(np.float64)
    tangent = np.cross(gt, rng.standard_normal(3))
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    tilt = np.radians(30.0)
    rounds = [np.cos(tilt) * gt + np.sin(tilt) * tangent,
              np.cos(tilt) * gt - np.sin(tilt) * tangent, gt]
    perms = [rng.permutation(n) for _ in rounds]
    idx = np.concatenate([p.reshape(-1, k) for p in perms])            # (3n/k, k)
    normals = np.concatenate([r[p].reshape(-1, k, 3) for r, p in zip(rounds, perms)])
    round_of = np.repeat(np.arange(3), n // k)                        # round of each patch
    return shape, torch.as_tensor(idx), torch.as_tensor(normals, dtype=torch.float32), round_of


def _stitched_rmse(strategy: str, round_weights: tuple[float, float, float]) -> float:
    shape, idx, normals, round_of = _disagreeing_candidates()
    weights = torch.as_tensor(np.asarray(round_weights)[round_of], dtype=torch.float32)
    weights = weights[:, None].expand(idx.shape).contiguous()
    cb = StitchEvalCallback(strategy=strategy, refine="none")
    cb.accumulate({"patch_normals": normals, "patch_weights": weights, "patch_idx": idx,
                   "shape_id": torch.zeros(len(idx), dtype=torch.long),
                   "points": torch.zeros(*idx.shape, 3)}, [shape])
    rows, cov = cb.evaluate([shape])
    assert cov["eval_covered"] == cov["eval_total"]
    return rows[0]["rmse"]


def test_select_keeps_the_highest_weight_candidate():
    """Only the truth has the highest weight: select scores ~0; picking any other candidate
    (e.g. the lowest weight) costs 30 degrees."""
    assert _stitched_rmse("select", (0.5, 0.4, 0.9)) < 1e-2
    assert _stitched_rmse("select", (0.9, 0.4, 0.5)) == pytest.approx(30.0, abs=0.05)


def test_mean_averages_the_candidates():
    """The tilted pair outweighs the truth, so select is 30 degrees off; their sign-aligned
    weighted mean is the truth."""
    assert _stitched_rmse("mean", (0.6, 0.6, 0.1)) < 1e-2
    assert _stitched_rmse("select", (0.6, 0.6, 0.1)) == pytest.approx(30.0, abs=0.05)
    # an asymmetric pair moves the mean off the truth: the weights are really used
    assert _stitched_rmse("mean", (0.9, 0.1, 0.1)) > 10.0


def test_callback_refines_fully_stitched_shapes():
    """refine=jet replaces stitched normals by the guided fit (the sphere: near exact)."""
    shape, idx, normals, round_of = _disagreeing_candidates(n=2000)
    weights = torch.as_tensor(np.asarray((0.9, 0.1, 0.1))[round_of], dtype=torch.float32)
    weights = weights[:, None].expand(idx.shape).contiguous()
    outputs = {"patch_normals": normals, "patch_weights": weights, "patch_idx": idx,
               "shape_id": torch.zeros(len(idx), dtype=torch.long),
               "points": torch.zeros(*idx.shape, 3)}
    rmse = {}
    for mode in ("none", "jet"):
        cb = StitchEvalCallback(strategy="select", refine={"mode": mode, "tau": 1.0})
        cb.accumulate(outputs, [shape])
        rmse[mode] = cb.evaluate([shape])[0][0]["rmse"]
    assert rmse["none"] == pytest.approx(30.0, abs=0.05)
    assert rmse["jet"] < 2.0  # an unguided-ish jet (tau=1) of the exact sphere points


def test_baselines_are_scored_on_the_same_clouds_and_logged_beside_the_network():
    from normalstitch.baselines import PCANormals
    from normalstitch.metrics import angle_errors_deg, rmse_deg

    cb = StitchEvalCallback(baselines=["pca_small", "jet_k16", "pca_large"])
    dm = FakeDataModule()
    with pytest.warns(UserWarning, match=r"\['pca_large'\] need more neighbours"):
        trainer = make_trainer(cb, max_epochs=2)
        trainer.fit(FakeModule("gt"), datamodule=dm)
    m = {k: float(v) for k, v in trainer.callback_metrics.items()}
    assert "val/baseline/pca_large/rmse_avg" not in m  # 450 neighbours > 140-point clouds
    by_cat = {}
    for shape in dm.val_shapes:  # a direct computation of the logged PCA-18 figures
        pred = PCANormals(18).predict(shape.points, shape.eval_idx)
        rmse = float(rmse_deg(angle_errors_deg(pred, shape.normals[shape.eval_idx])))
        by_cat.setdefault(shape.category, []).append(rmse)
    for cat, values in by_cat.items():
        assert m[f"val/baseline/pca_small/rmse/{cat}"] == pytest.approx(np.mean(values), rel=1e-5)
    assert m["val/baseline/pca_small/rmse_avg"] == pytest.approx(
        np.mean([np.mean(v) for v in by_cat.values()]), rel=1e-5)
    assert "val/baseline/jet_k16/rmse_avg" in m
    assert m["val/rmse_avg"] < 1e-3  # the network's own keys are untouched
    with pytest.raises(ValueError, match="unknown scale"):
        StitchEvalCallback(baselines=["pca_huge"])
