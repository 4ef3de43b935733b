"""The tiles of one giant file over Lightning's ranks (issue 32 item 3): ``estimate_tiled(...,
trainer=...)`` runs the prepare / tiles / assemble stages of the one-process run, so its
output is byte for byte the one-process output: through ``Trainer.predict`` in one process
(``trainer=cpu``), with the tiles run in another order as ranks would (the mst parity is
decided at assembly, in plan order), and with two gloo processes through the CLI (slow)."""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np
import pytest

from normalstitch.geometry.orient import OrientOptions
from normalstitch.inference import NormalEstimator, estimate_tiled, load_model
from normalstitch.inference.tiled import (
    TileRunner,
    assemble_tile,
    finish_tiled,
    prepare_tiles,
    remove_work,
)
from normalstitch.inference.tiled_files import StreamSource
from normalstitch.utils.timing import StageTimer
from tests.test_predict import _cli
from tests.test_tiled import _pca_predict, _scan, _write_las

KWARGS = {"max_points_in_memory": 20_000, "orient": "mst", "confidence": True}


@pytest.fixture(scope="module")
def estimator() -> NormalEstimator:
    model = load_model("fast_net", device="cpu")
    model.predict_patches = _pca_predict  # the cheap stand-in of tests/test_tiled.py
    # the budgets here are sized for the jet gate's reach; the shipped wide fit's 256-neighbour
    # ring would need larger tiles (its subset exactness: tests/test_refine.py)
    return NormalEstimator(model, device="cpu", refine={"wide_neighbours": 0})


@pytest.fixture(scope="module")
def alone(tmp_path_factory, estimator) -> tuple[Path, dict, bytes]:
    """A 40k-point LAZ in 13 tiles and its one-process (``trainer=None``) output."""
    folder = tmp_path_factory.mktemp("tiles")
    _write_las(folder / "scan.laz", _scan(40_000), np.random.default_rng(0))
    summary = estimate_tiled(folder / "scan.laz", folder / "alone.laz", estimator=estimator,
                             **KWARGS)
    return folder / "scan.laz", summary, (folder / "alone.laz").read_bytes()


def _same(a: dict, b: dict) -> bool:
    """Summaries equal but for their timings."""
    def counts(s: dict) -> dict:
        return {k: v for k, v in s.items() if k not in ("seconds", "ms_per_point", "output")}
    return counts(a) == counts(b)


def test_trainer_predict_in_one_process_writes_the_same_bytes(tmp_path, estimator, alone):
    src, summary, expected = alone
    ranks = estimate_tiled(src, tmp_path / "ranks.laz", estimator=estimator, trainer="cpu",
                           **KWARGS)
    assert (tmp_path / "ranks.laz").read_bytes() == expected
    assert _same(ranks, summary) and ranks["ranks"] == 1 and ranks["rank"] == 0
    assert summary["tiles"] >= 4 and summary["tiles_flipped"] >= 1  # mst parity at work
    assert not list(tmp_path.glob(".*"))  # the work folder removed


def test_assembly_in_plan_order_whatever_order_the_tiles_ran(tmp_path, estimator, alone):
    """Tiles run as two ranks would (each its share, last first), then assembled: the mst
    signs are those of the sequential run, because a tile's flip is decided at assembly
    against the tiles before it in the plan."""
    src, summary, expected = alone
    timer = StageTimer()
    plan = prepare_tiles(StreamSource(src, 1_000_000), tmp_path / "out.laz", estimator,
                         max_points_in_memory=KWARGS["max_points_in_memory"],
                         options=OrientOptions.from_config("mst"), confidence=True,
                         work_dir=tmp_path / "work", centres="auto", timer=timer)
    try:
        runner = TileRunner(plan, estimator)
        count = len(plan.tiles)
        order = list(range(count - 1, -1, -2)) + list(range(count - 2, -1, -2))
        stats = [runner.run(number) for number in order]
        flipped = sum(assemble_tile(plan, number, timer) for number in range(count))
        out = finish_tiled(plan, stats, flipped, timer, 0.0, ranks=2)
    finally:
        remove_work(plan)
    assert (tmp_path / "out.laz").read_bytes() == expected
    assert out["tiles_flipped"] == summary["tiles_flipped"] >= 1
    assert out["patches_run"] == summary["patches_run"]
    assert not list((tmp_path / "work").iterdir())


@pytest.mark.filterwarnings("ignore:Each 256-point patch covers")  # a small cloud, on purpose
def test_one_file_within_the_budget_with_a_trainer_is_read_whole(tmp_path, estimator, caplog):
    """``trainer=`` with one file that fits: estimated whole in this process, and said so."""
    from normalstitch.predict import predict_file
    from tests.conftest import predict_config

    _write_las(tmp_path / "small.laz", _scan(2_000), np.random.default_rng(1))
    with caplog.at_level(logging.WARNING):
        summary = predict_file(predict_config(input=tmp_path / "small.laz",
                                              output=tmp_path / "out.laz", trainer="ddp_cpu",
                                              max_points_in_memory=20_000),
                               estimator=estimator)
    assert "tiles" not in summary and summary["points"] == 2_000
    assert "estimated whole, in this one process" in caplog.text


@pytest.mark.slow
def test_ddp_cpu_two_processes_split_the_tiles_of_one_file(tmp_path, monkeypatch):
    """Two gloo processes through the CLI with the shipped network: the one-process run's
    bytes, one summary line, both ranks joined and both ran tiles."""
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # the same arithmetic in every process
    _write_las(tmp_path / "scan.laz", _scan(40_000), np.random.default_rng(0))
    # the wide fit off, as the fixture: the budget is sized for the jet gate's reach
    common = [f"input={tmp_path / 'scan.laz'}", "max_points_in_memory=20000", "orient=mst",
              "confidence=true", "refine={wide_neighbours: 0}"]
    one = _cli(tmp_path, *common, f"output={tmp_path / 'one.laz'}")
    two = _cli(tmp_path, *common, f"output={tmp_path / 'two.laz'}", "trainer=ddp_cpu")
    logs = two.stdout + two.stderr
    assert one.returncode == two.returncode == 0, one.stderr[-3000:] + logs[-5000:]
    assert (tmp_path / "two.laz").read_bytes() == (tmp_path / "one.laz").read_bytes()
    summaries = [ln for ln in two.stdout.splitlines() if re.match(r"\d+ normals -> ", ln)]
    assert len(summaries) == 1, two.stdout
    assert "MEMBER: 2/2" in logs, logs
    assert {int(r) for r in re.findall(r"done on rank (\d)", logs)} == {0, 1}, logs
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]  # no work folder left
