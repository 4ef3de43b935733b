"""``predict`` over many files through Lightning (issue 32 item 3): the files split over
ranks by ``Trainer.predict`` (``trainer=cpu`` here, ``trainer=ddp_cpu``'s two gloo processes
in the slow test), every output written once and byte for byte the one-process run's, the
same closing summary and an honest exit status."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from normalstitch.batch import estimate_files
from normalstitch.batch_lightning import _RankSampler, trainer_settings
from tests.test_predict import _cli
from tests.test_predict_files import _clouds

NAMES = [f"cloud_{k}.ply" for k in range(6)]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _counts(report: str) -> str:
    """The summary's first line without its timing."""
    return re.sub(r" in [\d.]+ s.*", "", report.splitlines()[0])


def test_rank_sampler_splits_without_padding():
    parts = [list(_RankSampler(5, rank, 2)) for rank in range(2)]
    assert parts == [[0, 2, 4], [1, 3]]
    assert list(_RankSampler(1, 1, 2)) == []  # more ranks than files: one idles


def test_trainer_presets():
    ddp = trainer_settings("ddp_cpu")
    assert (ddp["accelerator"], ddp["devices"]) == ("cpu", 2)
    assert ddp["strategy"]["process_group_backend"] == "gloo"
    assert "default_root_dir" not in ddp  # the training run folder has no meaning here
    with pytest.raises(ValueError, match="ddp_cpu"):
        trainer_settings("ddp_gpu")


def test_lightning_path_matches_in_process(tmp_path):
    """One process through ``Trainer.predict``: the same bytes, summary, skips, failures."""
    inputs = tmp_path / "in"
    _clouds(inputs, NAMES[:3], n=300)
    (inputs / "broken.ply").write_text("not a ply file\n")
    kwargs = {"method": "jet_k18", "progress": False, "device": "cpu"}
    alone = estimate_files(inputs, tmp_path / "alone", **kwargs)
    ranks = estimate_files(inputs, tmp_path / "ranks", trainer="cpu", **kwargs)
    assert _files(tmp_path / "ranks") == _files(tmp_path / "alone")
    assert len(ranks.written) == 3 and len(ranks.failed) == 1 and not ranks.ok
    assert _counts(ranks.report()) == _counts(alone.report())
    assert ranks.report().splitlines()[1:] == alone.report().splitlines()[1:]
    again = estimate_files(inputs, tmp_path / "ranks", trainer="cpu", **kwargs)
    assert len(again.skipped) == 3 and len(again.failed) == 1 and not again.written


@pytest.mark.slow
def test_ddp_cpu_two_processes(tmp_path):
    """Two gloo processes through the CLI: each output once, the one-process run's bytes,
    one summary, exit status 1 for the corrupt file."""
    inputs = tmp_path / "in"
    _clouds(inputs, NAMES, n=300)
    (inputs / "broken.ply").write_text("not a ply file\n")
    common = [f"input={inputs}", "method=jet_k18"]
    one = _cli(tmp_path, *common, f"output_dir={tmp_path / 'one'}")
    two = _cli(tmp_path, *common, f"output_dir={tmp_path / 'two'}", "trainer=ddp_cpu")
    assert one.returncode == two.returncode == 1, two.stdout[-3000:] + two.stderr[-5000:]
    assert _files(tmp_path / "two") == _files(tmp_path / "one")
    assert sorted(_files(tmp_path / "two")) == NAMES  # no temporaries, nothing twice
    summaries = [ln for ln in two.stdout.splitlines() if re.match(r"\d+ files: ", ln)]
    assert len(summaries) == 1, two.stdout
    assert _counts(summaries[0]) == _counts(one.stdout.strip().splitlines()[-2]) \
        == "7 files: 6 written (1,800 points), 0 skipped, 1 failed"
    assert two.stdout.count("FAILED") == 1
    # two ranks joined (the split itself: test_rank_sampler_splits_without_padding)
    assert "MEMBER: 2/2" in two.stdout + two.stderr, two.stdout + two.stderr
