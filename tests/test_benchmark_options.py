"""The benchmarks' option grammar (benchmarks/inference_options.parse_option): what each
part overrides, and that ``saved`` leaves the checkpoint's own settings alone."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import load_script

inference_options = load_script("benchmarks/inference_options.py")
parse_option = inference_options.parse_option


def test_plain_forces_float32_and_the_full_qst():
    assert parse_option("plain") == {"precision": "32", "qst_points": 0}


def test_saved_overrides_nothing_but_what_it_names():
    assert parse_option("saved") == {}
    assert parse_option("saved+r6") == {"overlap": 6.0}
    assert parse_option("saved+bf16+select") == {"precision": "bf16", "strategy": "select"}


@pytest.mark.parametrize(("name", "expected"), [
    ("plain+r12", {"precision": "32", "qst_points": 0, "overlap": 12.0}),
    ("bf16+qst64+r4.5", {"precision": "bf16", "qst_points": 64, "overlap": 4.5}),
    ("mean+norefine", {"precision": "32", "qst_points": 0, "strategy": "mean", "refine": "none"}),
    ("saved+wide256", {"refine": {"wide_neighbours": 256}}),
    ("saved+auto+wide0", {"refine": {"mode": "auto", "wide_neighbours": 0}}),
])
def test_parts_combine(name, expected):
    assert parse_option(name) == expected


@pytest.mark.parametrize("name", ["r", "rx", "qst", "fp8", "plain+median", "wide"])
def test_unknown_parts_are_refused_by_name(name):
    with pytest.raises(SystemExit, match="unknown option part"):
        parse_option(name)


def test_train_speed_times_the_lean_network_beside_a_baseline():
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "train_speed.py"
    out = subprocess.run(
        [sys.executable, str(script), "--patch-size=32", "--batch-size=4", "--points=2000",
         "--steps=1", "--threads=1", "--precisions", "32", "--nets", "lean",
         "--baseline", "HEAD"],
        capture_output=True, text=True, timeout=600, check=True).stdout
    lines = {line.split(":")[0].strip(): line for line in out.splitlines() if "s/step" in line}
    # the baseline commit times the full network, the working tree the lean one
    assert set(lines) == {"baseline HEAD   32", "current lean   32"}
    assert "x the baseline" in lines["current lean   32"]
    assert "largest loss difference" not in out  # only printed for the same network


def test_train_profile_lists_the_operators_of_a_lean_step():
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "train_profile.py"
    out = subprocess.run(
        [sys.executable, str(script), "--net=lean", "--patch-size=32", "--batch-size=4",
         "--points=2000", "--steps=1", "--threads=1", "--rows=8"],
        capture_output=True, text=True, timeout=600, check=True).stdout
    assert out.startswith("lean network, K=32 B=4 threads=1, 1 steps")
    assert "aten::mm" in out and "Self CPU time total" in out


large_cloud = load_script("benchmarks/large_cloud.py")


def _large_cloud_args(**kw):
    import argparse

    args = dict(patch_size=None, overlap=None, batch_size=64, fake_net=False, ckpt=None,
                qst_points=None, precision=None, threads=1, tiled=None)
    return argparse.Namespace(**{**args, **kw})


def test_large_cloud_runs_a_checkpoint_with_its_own_settings(tiny_ckpt):
    """Without --patch-size/--overlap/... the checkpoint's saved inference settings apply
    (the tiny model: K=16, r=3, mean + auto); given ones win; untrained: K=256, r=12."""
    from normalstitch.inference import load_model

    saved = load_model(tiny_ckpt).hparams.inference
    row = large_cloud.run_one(3000, _large_cloud_args(ckpt=str(tiny_ckpt)))
    assert (row["patch_size"], row["overlap"]) == (saved["patch_size"], saved["overlap"])
    assert row["strategy"] == saved["strategy"] and row["threads"] == 1
    assert row["all_finite"] and row["peak_rss_mib"] > 0
    given = large_cloud.run_one(3000, _large_cloud_args(ckpt=str(tiny_ckpt), overlap=5.0))
    assert given["overlap"] == pytest.approx(5.0, abs=0.05)
    untrained = large_cloud.run_one(3000, _large_cloud_args(fake_net=True))
    assert (untrained["patch_size"], untrained["overlap"]) == (256, pytest.approx(12, abs=0.1))


def test_the_fit_head_parts():
    assert parse_option("saved+nohead") == {"fit_head": False}
    assert parse_option("saved+head+norefine") == {"fit_head": True, "refine": "none"}


def test_the_wide_head_part():
    assert parse_option("saved+nowidehead") == {"wide_head": False}
    assert parse_option("saved+wide256+nowidehead") == {"wide_head": False,
                                                        "refine": {"wide_neighbours": 256}}
