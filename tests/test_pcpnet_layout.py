"""`data=pcpnet` end to end on a small folder in the PCPNet layout (train, select on the
validation list, test on the test list, report), and the layout's writer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from normalstitch.data.protocol import variant_name
from normalstitch.data.sources import PCPNetSource, SyntheticSource
from normalstitch.io import read_pcpnet_shape, write_pcpnet_shape

#: The fixture's lists, as the real dataset names them: (list file, shapes, categories).
SPLITS = {
    "trainingset_whitenoise.txt": (["sphere", "box"], ["none", "low", "high"]),
    "validationset_whitenoise.txt": (["cylinder"], ["none", "high"]),
    "testset_all.txt": (["ellipsoid", "torus"], ["none", "med", "gradient"]),
}


def build_pcpnet_folder(root: Path, num_points: int = 300, eval_points: int = 80) -> dict:
    """Analytic shapes written as NAME.xyz/.normals/.pidx plus lists/ (the real layout)."""
    lists = {}
    for list_file, (shapes, categories) in SPLITS.items():
        source = SyntheticSource(shapes, num_points=num_points, categories=categories,
                                 eval_points=eval_points, seed=5)
        names = []
        for shape in source.shapes():
            name = variant_name(shape.base_name, shape.category)
            write_pcpnet_shape(root, name, shape.points, shape.normals, shape.eval_idx)
            names.append(name)
        (root / "lists").mkdir(parents=True, exist_ok=True)
        (root / "lists" / list_file).write_text("\n".join(names) + "\n")
        lists[list_file] = names
    return lists


@pytest.fixture
def pcpnet_root(tmp_path):
    root = tmp_path / "pcpnet"
    return root, build_pcpnet_folder(root)


def test_written_shapes_read_back_exactly_as_the_benchmark_reader_sees_them(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3)).astype(np.float32)
    normals = rng.normal(size=(50, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    write_pcpnet_shape(tmp_path, "blob_noise_white_5.00e-02", points, normals, [3, 1, 49])
    cloud = read_pcpnet_shape(tmp_path, "blob_noise_white_5.00e-02")
    np.testing.assert_allclose(cloud.points, points, atol=1e-6)
    np.testing.assert_allclose(cloud.normals, normals, atol=1e-6)
    assert cloud.eval_idx.tolist() == [3, 1, 49]
    (shape,) = PCPNetSource(root=tmp_path, list_file=_list(tmp_path, ["blob_noise_white_5.00e-02"])).shapes()
    assert shape.category == "med" and shape.base_name == "blob"
    with pytest.raises(ValueError, match="indices outside"):
        write_pcpnet_shape(tmp_path, "bad", points, normals, [50])
    with pytest.raises(ValueError, match="one normal per point"):
        write_pcpnet_shape(tmp_path, "bad", points, normals[:10])


def _list(root: Path, names: list[str]) -> Path:
    path = root / "mine.txt"
    path.write_text("\n".join(names))
    return path


def test_pcpnet_data_trains_selects_on_validation_tests_on_test_and_reports(
        compose_cfg, pcpnet_root):
    from hydra.utils import instantiate
    from omegaconf import open_dict

    from normalstitch.report import build_report
    from normalstitch.report_runs import load_jobs
    from normalstitch.train import run

    root, lists = pcpnet_root
    cfg = compose_cfg("data=pcpnet", f"data.pcpnet_root={root}", "test=true",
                      "trainer.max_epochs=2", "trainer.limit_train_batches=3")
    dm = instantiate(cfg.data)
    dm.setup(None)
    assert [s.name for s in dm.train_shapes] == lists["trainingset_whitenoise.txt"]
    assert [s.name for s in dm.val_shapes] == lists["validationset_whitenoise.txt"]
    assert [s.name for s in dm.test_shapes] == lists["testset_all.txt"]

    with open_dict(cfg):
        del cfg["hydra"]  # as in the app: the job's config has no hydra node
    run(cfg)
    out = Path(cfg.paths.output_dir)

    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    val_shapes = {k.rsplit("/", 1)[1] for k in metrics if k.startswith("val/rmse/shape/")}
    test_shapes = {k.rsplit("/", 1)[1] for k in metrics if k.startswith("test/rmse/shape/")}
    # checkpoints are chosen on the validation list; the test list is only tested
    assert val_shapes == set(lists["validationset_whitenoise.txt"])
    assert test_shapes == set(lists["testset_all.txt"])
    assert {"test/rmse/none", "test/rmse/med", "test/rmse/gradient"} <= set(metrics)
    assert all(np.isfinite(metrics[k]) for k in metrics if k.startswith("test/rmse"))
    best = list((out / "checkpoints").glob("epoch*.ckpt"))
    assert best, "the validation monitor selected no checkpoint"

    text = build_report(load_jobs(out))  # the report reads the test metrics, not val
    assert "on the test shapes" in text
    row = next(ln for ln in text.splitlines() if "data=pcpnet" in ln)
    assert row.endswith(f"| completed | {metrics['test/rmse_avg']:.2f} |")


def test_missing_benchmark_files_name_the_list_and_the_shapes(compose_cfg, tmp_path):
    from hydra.utils import instantiate

    root = tmp_path / "pcpnet"
    lists = build_pcpnet_folder(root)
    missing = lists["trainingset_whitenoise.txt"][0]
    (root / f"{missing}.normals").unlink()
    cfg = compose_cfg("data=pcpnet", f"data.pcpnet_root={root}")
    with pytest.raises(Exception, match=f"trainingset_whitenoise.txt.*{missing}"):
        instantiate(cfg.data.train_source)
    cfg = compose_cfg("data=pcpnet", f"data.pcpnet_root={root}", "data.skip_missing=true")
    kept = instantiate(cfg.data.train_source).shapes()
    assert missing not in [s.name for s in kept] and len(kept) == 5
