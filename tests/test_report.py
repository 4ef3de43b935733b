"""The report turns fake multirun folders into the paper's tables."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from normalstitch import report
from normalstitch.report import CATEGORIES, build_report, main
from normalstitch.report_runs import load_jobs, read_metrics_csv


def _write_csv(path: Path, rows: list[dict[str, float | str]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = sorted({k for r in rows for k in r})
    with open(path, "w", newline="") as h:
        w = csv.DictWriter(h, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in keys})


def _hydra_job(root: Path, num: int, config: dict, overrides: list[str], rows: list[dict]) -> Path:
    job = root / str(num)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    _write_csv(job / "csv" / "metrics.csv", rows)
    return job


def _val_row(base: float, epoch: int, suffix: str = "") -> dict[str, float]:
    row = {f"val/rmse/{c}{suffix}": base + i for i, c in enumerate(CATEGORIES)}
    row[f"val/rmse_avg{suffix}"] = base + 2.5
    row["epoch"] = epoch
    row["step"] = 10 * epoch
    return row


def test_read_metrics_csv_last_and_best(tmp_path):
    path = tmp_path / "metrics.csv"
    _write_csv(
        path,
        [
            {"train/loss": 1.0, "step": 0, "epoch": 0},
            {"val/rmse_avg": 20.0, "step": 1, "epoch": 0},
            {"train/loss": 0.5, "step": 2, "epoch": 1},
            {"val/rmse_avg": 10.0, "step": 3, "epoch": 1},
            {"val/rmse_avg": 15.0, "step": 5, "epoch": 2},
        ],
    )
    assert read_metrics_csv(path)["val/rmse_avg"] == 15.0
    best = read_metrics_csv(path, select="best")
    assert best["val/rmse_avg"] == 10.0 and best["epoch"] == 1.0
    assert best["train/loss"] == 0.5


def test_ablation_table_from_hydra_folders(tmp_path):
    variants = ["basic", "multi_branch", "full"]
    for i, v in enumerate(variants):
        cfg = {"model": {"net": {"variant": v}}, "data": {"patch_size": 32, "num_patches": 40}}
        rows = [
            {"train/loss": 1.0, "step": 0, "epoch": 0},
            _val_row(30.0, 0),
            _val_row(10.0 - i, 1),
        ]
        _hydra_job(tmp_path, i, cfg, [f"model.net.variant={v}", "+experiment=ablation"], rows)
    (tmp_path / "multirun.yaml").write_text("{}")
    jobs = load_jobs(tmp_path)
    assert [j.path.name for j in jobs] == ["0", "1", "2"]
    text = build_report(jobs)
    table = text.split("## Ablation")[1].split("##")[0]
    lines = [ln for ln in table.splitlines() if ln.startswith("|")]
    assert lines[0] == "| Category | Basic | Multi-Branch | Multi-Branch + Aggregation |"
    assert [ln.split("|")[1].strip() for ln in lines[2:]] == [
        "None",
        "Low",
        "Med",
        "High",
        "Gradient",
        "Stripes",
        "Average",
    ]
    assert lines[2] == "| None | 10.00 | 9.00 | 8.00 |"
    assert lines[-1] == "| Average | 12.50 | 11.50 | 10.50 |"
    # one model per variant, all with the same K and M: no patch table
    assert "## Patch size" not in text
    assert "`model.net.variant=basic`" in text


def test_patch_table_from_metrics_json_with_several_counts(tmp_path):
    grid = {1024: [1152, 2304], 512: [2304, 6144]}
    for i, (k, counts) in enumerate(grid.items()):
        metrics = {}
        for j, m in enumerate(counts):
            row = _val_row(7.0 + i + 0.1 * j, 0, f"@M{m}")
            metrics.update({key: v for key, v in row.items() if "/" in key})
            metrics[f"val/ms_per_point@M{m}"] = 0.08 * (j + 1)
            metrics[f"val/overlap@M{m}"] = m * k / 100_000
        metrics["val/rmse_avg"] = metrics[f"val/rmse_avg@M{counts[0]}"]
        record = {
            "format": 1,
            "status": "completed",
            "task_name": "patch_sweep",
            "overrides": [f"data.patch_size={k}", "+experiment=patch_sweep"],
            "config": {
                "data": {"patch_size": k, "num_patches": counts[0]},
                "model": {"net": {"variant": "full"}},
            },
            "metrics": metrics,
        }
        job = tmp_path / str(i)
        job.mkdir()
        (job / "metrics.json").write_text(json.dumps(record))
    out = tmp_path / "report" / "table.md"
    assert main([str(tmp_path), "--out", str(out)]) == 0
    text = out.read_text()
    table = text.split("## Patch size")[1].split("##")[0]
    lines = [ln for ln in table.splitlines() if ln.startswith("|")]
    assert lines[0] == "| Category | K=1024 M=1152 | K=1024 M=2304 | K=512 M=2304 | K=512 M=6144 |"
    assert lines[2] == "| None | 7.00 | 7.10 | 8.00 | 8.10 |"
    assert lines[-3].startswith("| Average | 9.50 | 9.60 |")
    assert lines[-2] == "| Time (ms/p) | 0.080 | 0.160 | 0.080 | 0.160 |"
    assert lines[-1] == "| Overlap | 11.8 | 23.6 | 11.8 | 31.5 |"
    assert "## Ablation" not in text  # a single variant
    assert "completed" in text
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_interpolated_config_resolves_with_hydra_yaml(tmp_path):
    """Presets pick sizes with ${hydra:runtime.choices.scale}; the report resolves them."""
    cfg = {
        "grid": {"table": {"cpu": {"patch_size": 32}, "paper": {"patch_size": 1024}}},
        "data": {"patch_size": "${grid.table.${hydra:runtime.choices.scale}.patch_size}"},
        "model": {"net": {"variant": "full"}},
    }
    job = _hydra_job(tmp_path, 0, cfg, [], [_val_row(5.0, 0)])
    (job / ".hydra" / "hydra.yaml").write_text(
        yaml.safe_dump({"hydra": {"runtime": {"choices": {"scale": "cpu"}}}})
    )
    (jobs,) = load_jobs(tmp_path)
    assert jobs.get("data.patch_size") == 32


def test_empty_folder_says_no_runs(tmp_path, capsys):
    assert main([str(tmp_path)]) == 0
    assert "no runs yet" in capsys.readouterr().out


def test_missing_values_are_dashes(tmp_path):
    for i, v in enumerate(["basic", "full"]):
        row = {"val/rmse/none": 5.0 + i, "step": 0, "epoch": 0}
        _hydra_job(tmp_path, i, {"model": {"net": {"variant": v}}}, [], [row])
    text = build_report(load_jobs(tmp_path))
    assert f"| Low | {report.MISSING} | {report.MISSING} |" in text
    # the average falls back to the mean of the categories that are there
    assert "| Average | 5.00 | 6.00 |" in text


def test_not_a_folder(tmp_path):
    with pytest.raises(SystemExit):
        main([str(tmp_path / "nope")])


def test_a_malformed_metrics_json_is_named_and_the_rest_reported(tmp_path, capsys):
    for i, v in enumerate(["basic", "full"]):
        cfg = {"model": {"net": {"variant": v}}, "data": {"patch_size": 32, "num_patches": 40}}
        _hydra_job(tmp_path, i, cfg, [f"model.net.variant={v}"], [_val_row(10.0 + i, 1)])
    (tmp_path / "1" / "metrics.json").write_text('{"status": "completed", "metr')  # cut off
    jobs = load_jobs(tmp_path)
    assert [j.status for j in jobs] == ["unknown", "unreadable"]
    assert "1/metrics.json: malformed" in capsys.readouterr().err
    # both jobs still make the table, the damaged one from its CSV history
    assert jobs[1].metrics["val/rmse_avg"] == 13.5
    assert "| Average | 12.50 | 13.50 |" in build_report(jobs)


def test_report_writes_a_chart_of_rmse_per_category_beside_the_markdown(tmp_path):
    from normalstitch.report import category_chart_data
    from normalstitch.report_runs import load_jobs

    for i in range(2):
        job = tmp_path / "runs" / str(i)
        job.mkdir(parents=True)
        metrics = {k: v for k, v in _val_row(7.0 + i, 0).items() if "/" in k}
        (job / "metrics.json").write_text(json.dumps({
            "format": 1, "status": "completed", "task_name": "t",
            "overrides": [f"model.net.variant={('basic', 'full')[i]}", "scale=tiny"],
            "config": {"model": {"net": {"variant": ("basic", "full")[i]}}},
            "metrics": metrics}))
    data = category_chart_data(load_jobs(tmp_path / "runs"))
    # the variants' names, without the override every job shares (issue 33, item 13)
    assert list(data) == ["Basic", "Multi-Branch + Aggregation"]
    assert data["Multi-Branch + Aggregation"]["None"] == pytest.approx(8.0)
    out = tmp_path / "report.md"
    assert main([str(tmp_path / "runs"), "--out", str(out)]) == 0
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_the_chart_legend_sits_beside_the_bars(tmp_path):
    import matplotlib.pyplot as plt

    from normalstitch.viz import render_category_bars

    captured = {}
    real_save = plt.Figure.savefig

    def spy(fig, *args, **kwargs):
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        ax = fig.axes[0]
        captured["legend"] = ax.get_legend().get_window_extent(renderer)
        captured["axes"] = ax.get_window_extent(renderer)
        captured["figure"] = fig.bbox
        return real_save(fig, *args, **kwargs)

    plt.Figure.savefig = spy
    try:
        render_category_bars({f"column {i}": {"None": 5.0 + i, "High": 20.0} for i in range(4)},
                             tmp_path / "c.png")
    finally:
        plt.Figure.savefig = real_save
    assert captured["legend"].x0 >= captured["axes"].x1  # not over the bars
    assert captured["legend"].x1 <= captured["figure"].x1 + 1  # and not cut off


def test_one_markdown_table_writer_for_evaluate_and_report():
    from normalstitch import evaluate
    from normalstitch.utils.markdown import markdown_table

    assert report.markdown_table is markdown_table is evaluate.markdown_table
    assert markdown_table(["", "a"], [["x", "1.00"], ["y", ""]], first_align="---") == (
        "| | a |\n|---|---:|\n| x | 1.00 |\n| y | |")
    assert markdown_table(["K", "RMSE"], [["64", "9.50"]]).splitlines()[1] == "|:---|---:|"


def test_ablation_authors_reports_both_aggregation_layers_side_by_side(tmp_path):
    # the four jobs of +experiment=ablation ablation_column=basic,multi_branch,full,full_authors:
    # basic/multi_branch carry the width too
    # (it only counts where the variant has the aggregation layer)
    columns = [("basic", 2048), ("multi_branch", 0), ("full", 0), ("full", 2048)]
    for i, (variant, width) in enumerate(columns):
        cfg = {"model": {"net": {"variant": variant, "feedforward_dim": width}}}
        _hydra_job(tmp_path, i, cfg, [f"ablation_column={variant}"], [_val_row(10.0 + i, 1)])
    table = build_report(load_jobs(tmp_path)).split("## Ablation")[1].split("##")[0]
    header = next(ln for ln in table.splitlines() if ln.startswith("| Category"))
    assert header == ("| Category | Basic | Multi-Branch | Multi-Branch + Aggregation | "
                      "Multi-Branch + Aggregation (authors' layer, FF 2048) |")
    average = next(ln for ln in table.splitlines() if ln.startswith("| Average"))
    assert average.split("|")[2:6] == [" 12.50 ", " 13.50 ", " 14.50 ", " 15.50 "]


def test_ablation_reports_the_fit_head_beside_the_same_network_without(tmp_path):
    # +experiment=ablation ablation_column=full,full_fit (issue 30's ablation row)
    for i, head in enumerate(["none", "jet"]):
        cfg = {"model": {"net": {"variant": "full", "feedforward_dim": 0, "fit_head": head}}}
        _hydra_job(tmp_path, i, cfg, [], [_val_row(12.0 - i, 1)])
    table = build_report(load_jobs(tmp_path)).split("## Ablation")[1].split("##")[0]
    header = next(ln for ln in table.splitlines() if ln.startswith("| Category"))
    assert header == ("| Category | Multi-Branch + Aggregation | "
                      "Multi-Branch + Aggregation + jet fit head |")
    average = next(ln for ln in table.splitlines() if ln.startswith("| Average"))
    assert average.split("|")[2:4] == [" 14.50 ", " 13.50 "]


def test_ablation_preset_has_the_fit_head_column(compose_cfg):
    fit = compose_cfg("+experiment=ablation", "ablation_column=full_fit")
    assert (fit.model.net.variant, fit.model.net.fit_head) == ("full", "jet")
    assert fit.model.net.feedforward_dim == 0 and not fit.model.net.freeze_backbone
    for column in ("basic", "multi_branch", "full", "full_authors"):
        assert compose_cfg("+experiment=ablation", f"ablation_column={column}").model.net.fit_head == "none"


def test_ablation_preset_has_the_authors_column(compose_cfg):
    cfg = compose_cfg("+experiment=ablation", "ablation_column=full_authors")
    assert cfg.model.net.variant == "full" and cfg.model.net.feedforward_dim == 2048
    assert cfg.hydra.sweeper.params.ablation_column == "basic,multi_branch,full"
    plain = compose_cfg("+experiment=ablation", "ablation_column=full")
    assert plain.model.net.feedforward_dim == 0 and plain.stitch.strategy == "select"


def test_ablation_table_shows_the_baselines_logged_on_the_same_clouds(tmp_path):
    for i, variant in enumerate(["basic", "full"]):
        row = _val_row(10.0 + i, 1)
        for name, base in (("pca_medium", 20.0), ("jet_small", 30.0)):
            row.update({f"val/baseline/{name}/rmse/{c}": base + j
                        for j, c in enumerate(CATEGORIES)})
            row[f"val/baseline/{name}/rmse_avg"] = base + 2.5
        _hydra_job(tmp_path, i, {"model": {"net": {"variant": variant}}}, [], [row])
    table = build_report(load_jobs(tmp_path)).split("## Ablation")[1].split("##")[0]
    header = next(ln for ln in table.splitlines() if ln.startswith("| Category"))
    assert header.endswith("| Basic | Multi-Branch + Aggregation | PCA-112 | Jet-18 |")
    average = next(ln for ln in table.splitlines() if ln.startswith("| Average"))
    assert average.split("|")[-3:-1] == [" 22.50 ", " 32.50 "]


def test_lean_sweep_report_has_a_row_per_variant_with_time_and_size(tmp_path):
    for i, variant in enumerate(["plain", "lean"]):
        row = _val_row(10.0 + i, 1)
        row["val/ms_per_point"] = 0.5 - 0.2 * i
        row["model/params"] = 1_900_000 - 700_000 * i
        _hydra_job(tmp_path, i, {"lean_variant": variant,
                                 "model": {"net": {"variant": "full"}}}, [], [row])
    text = build_report(load_jobs(tmp_path))
    table = text.split("## Lean variants")[1].split("##")[0]
    lines = [ln for ln in table.splitlines() if ln.startswith("| ")]
    assert lines[0].endswith("| Average | ms/point | Parameters |")
    assert lines[1].startswith("| plain |") and lines[1].endswith("| 12.50 | 0.500 | 1.900 M |")
    assert lines[2].startswith("| lean |") and lines[2].endswith("| 13.50 | 0.300 | 1.200 M |")


def test_lean_sweep_preset_trains_what_inference_runs(compose_cfg):
    plain = compose_cfg("+experiment=lean_sweep", "lean_variant=plain", "scale=cpu")
    lean = compose_cfg("+experiment=lean_sweep", "lean_variant=lean", "scale=cpu")
    assert plain.model.net.qst_points is None and plain.model.net.k == 20
    assert (lean.model.net.qst_points, lean.model.net.k, lean.model.net.qst_point_width) == (
        16, 16, 256)
    assert lean.model.inference.qst_points == 16  # the checkpoint infers as it trained
    assert plain.seed == lean.seed and plain.data.patch_size == lean.data.patch_size
    sweep = compose_cfg("+experiment=lean_sweep").hydra.sweeper.params.lean_variant
    assert sweep == "plain,qst_quarter,k16,narrow_qst,lean"
