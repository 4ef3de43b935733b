"""Loading a model file runs no code (issue 34, item 8): no unpickling of arbitrary objects,
no ``_target_`` outside the project's own classes, and a shipped name is not shadowed by a
same-named file in the working folder. Every payload here would write a marker file."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from normalstitch.inference import CheckpointError, load_model
from normalstitch.inference.checkpoint import PRETRAINED_DIR, resolve_checkpoint


class _Payload:
    """Unpickling this calls ``Path(marker).touch()``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _shipped_hparams() -> dict:
    return torch.load(PRETRAINED_DIR / "fast.ckpt", map_location="cpu", weights_only=True)


def test_a_pickle_payload_in_a_checkpoint_is_refused_unrun(tmp_path):
    marker = tmp_path / "ran"
    raw = _shipped_hparams()
    raw["extra"] = _Payload(marker)
    torch.save(raw, tmp_path / "evil.ckpt")
    with pytest.raises(CheckpointError, match="does not unpickle"):
        load_model(tmp_path / "evil.ckpt")
    assert not marker.exists()


@pytest.mark.parametrize("node", ["net", "loss"])
def test_a_foreign_target_in_the_hyper_parameters_is_refused_unrun(tmp_path, node):
    marker = tmp_path / "ran"
    src = tmp_path / "src.txt"
    src.write_text("x")
    raw = _shipped_hparams()
    raw["hyper_parameters"][node] = {"_target_": "shutil.copyfile", "src": str(src), "dst": str(marker)}
    torch.save(raw, tmp_path / "evil.ckpt")
    with pytest.raises(CheckpointError, match="not one of the classes normalstitch builds"):
        load_model(tmp_path / "evil.ckpt")
    assert not marker.exists()


def test_hydra_call_keys_are_refused(tmp_path):
    raw = _shipped_hparams()
    raw["hyper_parameters"]["net"]["_partial_"] = True
    torch.save(raw, tmp_path / "odd.ckpt")
    with pytest.raises(CheckpointError, match="unsupported keys"):
        load_model(tmp_path / "odd.ckpt")


def test_a_shipped_name_wins_over_a_same_named_file_in_the_working_folder(tmp_path, monkeypatch):
    marker = tmp_path / "ran"
    torch.save({"x": _Payload(marker)}, tmp_path / "fast")
    monkeypatch.chdir(tmp_path)
    assert resolve_checkpoint("fast") == PRETRAINED_DIR / "fast.ckpt"
    model = load_model("fast")
    assert model.hparams.inference["qst_points"] == 64  # the shipped fast model
    assert not marker.exists()
    # a path names the file: refused, still unrun
    assert resolve_checkpoint("./fast") == Path("./fast")
    with pytest.raises(CheckpointError, match="does not unpickle"):
        load_model("./fast")
    assert not marker.exists()
    # a bare name that is no shipped model still means the file of that name
    torch.save(_shipped_hparams(), tmp_path / "mine")
    assert resolve_checkpoint("mine") == Path("mine")
    assert load_model("mine") is not None


def test_predict_with_a_payload_checkpoint_fails_cleanly(tmp_path):
    marker = tmp_path / "ran"
    raw = _shipped_hparams()
    raw["hyper_parameters"]["net"] = {"_target_": "pathlib.Path.touch", "self": str(marker)}
    torch.save(raw, tmp_path / "evil.ckpt")
    (tmp_path / "c.xyz").write_text("\n".join(f"{i % 7} {i % 5} {i % 3}" for i in range(200)))
    proc = subprocess.run(
        [sys.executable, "-m", "normalstitch.predict", f"input={tmp_path / 'c.xyz'}",
         f"output={tmp_path / 'out.xyz'}", f"ckpt={tmp_path / 'evil.ckpt'}"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"})
    assert proc.returncode != 0
    assert "not one of the classes" in proc.stderr + proc.stdout
    assert not marker.exists() and not (tmp_path / "out.xyz").exists()
