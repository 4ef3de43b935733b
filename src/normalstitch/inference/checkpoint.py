"""Checkpoints for inference: the shipped models, reading, and building the module.

A checkpoint is a path, or the name of a model shipped in the package
(``src/normalstitch/pretrained/<name>.ckpt``, provenance beside it as ``<name>.yaml``):
``"default"`` (what ``None`` loads), ``"fast"``, ``"fast_fit"``, ``"fast_net"`` and ``"v3"`` (:func:`pretrained_names`
lists them; README.md "The shipped models" says what each is).

Every failure is a :class:`CheckpointError` (a ``ValueError``) whose message names the file
and what to do, whether the file is missing, corrupt, foreign or made for another
architecture.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import torch

from normalstitch.inference.settings import check_inference_settings
from normalstitch.stitching.refine_options import RefineOptions

#: Where the project's trained default model is shipped (inside the package).
PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "pretrained"
DEFAULT_CHECKPOINT = PRETRAINED_DIR / "default.ckpt"
#: what a shipped model's name looks like: no path separator, no suffix
_SHIPPED_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or was made for an incompatible configuration."""


class NoDefaultModelError(CheckpointError):
    """``checkpoint=None`` was asked for, but no trained default model ships yet."""


def default_checkpoint() -> Path:
    """Path of the shipped default model.

    Raises:
        NoDefaultModelError: when the package does not contain one yet.
    """
    if not DEFAULT_CHECKPOINT.is_file():
        raise NoDefaultModelError(
            "No default model ships with this version of normalstitch "
            f"(looked for {DEFAULT_CHECKPOINT}). Train one with "
            "`python -m normalstitch.train` (checkpoints land in "
            "<run dir>/checkpoints/) and pass it: estimate_normals(points, checkpoint=PATH) "
            "or `python -m normalstitch.predict input=... output=... ckpt=PATH`."
        )
    return DEFAULT_CHECKPOINT


def pretrained_names() -> list[str]:
    """Names of the models shipped in the package (``checkpoint=<name>`` loads one)."""
    return sorted(p.stem for p in PRETRAINED_DIR.glob("*.ckpt"))


def resolve_checkpoint(checkpoint: str | Path | None) -> Path:
    """The file a ``checkpoint`` argument means: ``None`` the shipped default; a bare name
    (``"fast"``, a ``str`` without separator or suffix) the shipped model of that name, or
    a file of that name where none ships; anything else (``"./fast"``, a ``Path``) the path
    as given (:func:`read_checkpoint` reports it missing).

    Raises:
        NoDefaultModelError: ``None`` and no default model ships.
        CheckpointError: a bare name that is neither a file nor a shipped model.
    """
    if checkpoint is None:
        return default_checkpoint()
    path = Path(checkpoint)
    if not isinstance(checkpoint, str) or not _SHIPPED_NAME.fullmatch(checkpoint):
        return path  # a path (``./fast``, ``runs/last.ckpt``, a Path object): the file
    # a bare name means the shipped model first: a same-named file that happens to lie in
    # the working folder must not be loaded in its place (``./fast`` loads that file)
    shipped = PRETRAINED_DIR / f"{checkpoint}.ckpt"
    if shipped.is_file():
        return shipped
    if path.exists():
        return path
    raise CheckpointError(
        f"Checkpoint {str(checkpoint)!r} is neither a file nor a shipped model (shipped: "
        f"{', '.join(pretrained_names()) or 'none'}); pass the .ckpt file of a run.")


def load_model(checkpoint: str | Path | None = None, device: str | torch.device = "cpu"):
    """Loads a :class:`~normalstitch.models.module.NormalStitchModule` for inference.

    Args:
        checkpoint: a Lightning checkpoint written by ``normalstitch.train``, the name of a
            shipped model (``"default"``, ``"fast"``: :func:`resolve_checkpoint`), or
            ``None`` for the shipped default model.
        device: where to put the network.

    Returns:
        The module in eval mode on ``device``.

    Raises:
        CheckpointError: missing, unreadable, or not a normalstitch checkpoint, or made for an
            architecture this version cannot build (the message says which).
    """
    path = resolve_checkpoint(checkpoint)
    return model_from_checkpoint(read_checkpoint(path), path).to(device).eval()


def read_checkpoint(path: Path) -> dict:
    """The checkpoint dict of ``path``, with the errors of :func:`load_model`."""
    if path.is_dir():
        raise CheckpointError(
            f"Checkpoint {path} is a directory, not a checkpoint file (pass e.g. "
            f"{path / 'checkpoints' / 'last.ckpt'})."
        )
    if not path.is_file():
        raise CheckpointError(f"Checkpoint {path} does not exist (pass the .ckpt file of a run).")
    try:
        # weights_only: tensors and plain containers only. A full unpickler would run any
        # code a crafted file carries; every checkpoint normalstitch writes loads this way.
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Unsupported global" not in str(exc):  # random bytes: a damaged file
            raise CheckpointError(
                f"Checkpoint {path} could not be read (the file is corrupt or truncated: "
                f"{str(exc).splitlines()[-1][:200]}) — use another checkpoint (e.g. last.ckpt)."
            ) from exc
        raise CheckpointError(
            f"Checkpoint {path} holds objects other than tensors and plain containers, "
            "which normalstitch does not unpickle (that could run code the file carries): "
            f"{_unsupported_global(exc)}. Use a checkpoint written by normalstitch.train or "
            "normalstitch.export."
        ) from exc
    except Exception as exc:  # torch raises many types for damaged files
        raise CheckpointError(
            f"Checkpoint {path} could not be read ({type(exc).__name__}: {exc}); "
            "the file is corrupt or truncated — use another checkpoint (e.g. last.ckpt)."
        ) from exc
    if not isinstance(raw, dict) or "state_dict" not in raw:
        raise CheckpointError(f"{path} is not a Lightning checkpoint (no 'state_dict').")
    return raw


def _unsupported_global(exc: Exception) -> str:
    """The 'Unsupported global: ...' line of torch's weights-only refusal."""
    lines = [line.strip() for line in str(exc).splitlines() if "Unsupported global" in line]
    # keep "Unsupported global: GLOBAL x.y", not torch's advice to allow-list it
    return lines[0].split(" was not an allowed global")[0] if lines else type(exc).__name__


def model_from_checkpoint(raw: dict, path: Path):
    """Builds the module a checkpoint dict describes (``path`` only names it in errors)."""
    from normalstitch.models.module import NormalStitchModule

    hparams = raw.get("hyper_parameters") or {}
    if "net" not in hparams:
        raise CheckpointError(
            f"{path} was not written by normalstitch.train (no 'net' hyper-parameters)."
        )
    try:
        check_inference_settings(dict(hparams.get("inference") or {}))
        RefineOptions.from_config((hparams.get("inference") or {}).get("refine"))
    except (ValueError, TypeError) as exc:  # an edited or foreign block: say so on load
        raise CheckpointError(f"Checkpoint {path}: its inference block is invalid: {exc}") from exc
    # Build from the dict already in memory rather than load_from_checkpoint(path), which
    # would read and unpickle the file a second time.
    try:
        model = NormalStitchModule(**hparams)
    except Exception as exc:
        raise CheckpointError(
            f"Checkpoint {path} could not be turned into a model ({type(exc).__name__}: {exc})."
        ) from exc
    try:
        model.load_state_dict(raw["state_dict"], strict=True)
    except RuntimeError as exc:  # state-dict mismatch: another architecture
        raise CheckpointError(
            f"Checkpoint {path} does not match the architecture it describes "
            f"(net config {hparams.get('net')}): {str(exc).splitlines()[0]}"
        ) from exc
    return model
