"""Export a training checkpoint as a small inference checkpoint (how the default model ships).

    python -m normalstitch.export outputs/default_model/checkpoints/last.ckpt \\
        src/normalstitch/pretrained/default.ckpt --set qst_points=64 --provenance run.yaml

A Lightning checkpoint also carries optimizer moments, loop and callback state (about three
times the weights). The export keeps what :func:`normalstitch.inference.load_model` needs:
the weights, the hyper-parameters that rebuild the network, and the inference defaults
(``--set key=value`` changes those, e.g. a QST subsample that was measured to be safe);
``--cloud-fit HEAD.pt`` attaches a cloud fit head trained on stitched clouds, and
``--cloud-fit-from-patch-head`` moves a network's patch fit head onto the stitched cloud
(the same weights, on the stitched features: one fit per point instead of one per patch
point; how ``fast`` is made from ``fast_fit``'s weights); ``--wide-head HEAD.pt`` attaches
a wide fit head (learned weights of the refinement's wide fit on noisy regions).
It loads the result back through ``load_model`` and checks that the network's outputs are
unchanged before replacing ``OUT`` atomically. ``--provenance`` copies a YAML file (the
command, config and measured accuracy of the run) beside it as ``OUT`` with ``.yaml``.
What the export did is recorded in the file's ``normalstitch_export`` (its source, a
BatchNorm recalibration), with an exported source's own record kept under ``previous``.
"""

from __future__ import annotations

import argparse
import copy
import shutil
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from normalstitch.inference import (
    CheckpointError,
    load_model,
    model_from_checkpoint,
    read_checkpoint,
    resolve_checkpoint,
)
from normalstitch.stitching.refine_options import RefineOptions
from normalstitch.utils.atomic import atomic_path


def boolean(value: str) -> bool:
    """``true``/``false`` (any case) as a bool."""
    if value.lower() not in ("true", "false"):
        raise ValueError(value)
    return value.lower() == "true"


#: Inference defaults ``--set`` may change, with their parsers.
INFERENCE_KEYS = {
    "patch_size": int,
    "overlap": float,
    "sigma": float,
    "strategy": str,
    "qst_points": int,
    "precision": str,
    "batch_size": int,
    "patch_mode": str,
    "fit_head": boolean,
    "cloud_fit": boolean,
    "wide_head": boolean,
}


#: Fields of the ``refine`` block (``--set refine.mode=auto``), with their parsers: every
#: field of :class:`RefineOptions`, read from the dataclass so a new setting is settable here
REFINE_KEYS = {f.name: {"int": int, "float": float, "str": str}[getattr(f.type, "__name__", f.type)]
               for f in fields(RefineOptions)}


def _parse_value(item: str, key: str, parser: Any, value: str) -> Any:
    try:
        return parser(value)
    except ValueError:
        raise SystemExit(f"export: --set {item!r}: {key} must be {parser.__name__}, "
                         f"got {value!r}") from None


def _parse_sets(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        field = key.removeprefix("refine.")
        if key.startswith("refine.") and sep and field in REFINE_KEYS:
            out.setdefault("refine", {})[field] = _parse_value(item, key, REFINE_KEYS[field], value)
            continue
        if not sep or key not in INFERENCE_KEYS:
            raise SystemExit(
                f"export: --set takes KEY=VALUE with KEY one of {sorted(INFERENCE_KEYS)} or "
                f"refine.<{'|'.join(REFINE_KEYS)}>, got {item!r}"
            )
        out[key] = (None if value.lower() in ("null", "none")
                    else _parse_value(item, key, INFERENCE_KEYS[key], value))
    return out


#: Suffixes an exported checkpoint may have (anything else, e.g. ``.yaml``, is a mistake).
CHECKPOINT_SUFFIXES = (".ckpt", ".pt", ".pth")


def check_destination(src: Path, dst: Path) -> None:
    """Refuses a destination that is the source itself (stripping a training checkpoint in
    place would make its run unresumable) or that has no checkpoint suffix.

    Raises:
        SystemExit: with the reason.
    """
    if dst.suffix.lower() not in CHECKPOINT_SUFFIXES:
        raise SystemExit(f"export: the output {str(dst)!r} must end in one of "
                         f"{', '.join(CHECKPOINT_SUFFIXES)} (got {dst.suffix or 'no suffix'!r}); "
                         "did the arguments shift? usage: export SRC DST [--provenance P.yaml]")
    if dst.exists() and src.exists() and dst.resolve() == src.resolve():
        raise SystemExit(f"export: the output {str(dst)!r} is the source checkpoint itself; "
                         "exporting strips the optimiser state a resume needs. Name another file.")


def _merge_inference(saved: dict[str, Any], sets: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint's inference block with ``sets`` applied; a ``refine`` part changes only
    the fields it names (over the saved block, or the defaults of a checkpoint without one)
    and is validated here, so a bad value fails the export rather than the first user."""
    from normalstitch.inference import check_inference_settings

    merged = {**saved, **{k: v for k, v in sets.items() if k != "refine"}}
    try:
        if "refine" in sets:
            base = asdict(RefineOptions.from_config(saved.get("refine")))
            merged["refine"] = asdict(RefineOptions(**{**base, **sets["refine"]}))
        return check_inference_settings(merged)
    except ValueError as exc:  # the checkpoint would be unusable: refuse to write it
        raise SystemExit(f"export: {exc}") from None


def read_cloud_fit(path: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The ``(config, state_dict)`` of a cloud fit head file (``experiments/train_cloud_fit.py``
    writes ``{"config": ..., "state_dict": ...}``), checked by building the head.

    Raises:
        SystemExit: unreadable, not such a file, or a state that does not fit its config.
    """
    from normalstitch.models.cloud_fit import CLOUD_FIT_KEYS, build_cloud_fit

    return _read_head_file(path, "--cloud-fit", "cloud fit head", CLOUD_FIT_KEYS, build_cloud_fit)


def read_wide_head(path: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The ``(config, state_dict)`` of a wide fit head file (``experiments/train_wide_head.py``
    writes ``{"config": ..., "state_dict": ..., "provenance": ...}``), checked by building
    the head and loading the state into it.

    Raises:
        SystemExit: unreadable, not such a file, or a state that does not fit its config.
    """
    from normalstitch.models.wide_head import WIDE_HEAD_KEYS, build_wide_head

    return _read_head_file(path, "--wide-head", "wide fit head", WIDE_HEAD_KEYS, build_wide_head)


def _read_head_file(path: Path, option: str, what: str, defaults: dict[str, Any], build
                    ) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """A head file's ``(config with every key of defaults, state_dict)``, checked by
    ``build(config)`` loading the state strictly; ``option``/``what`` name it in the error."""
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
        # every key written out: a later change of a default must not change a shipped head
        config, state = {**defaults, **dict(raw["config"])}, dict(raw["state_dict"])
        build(dict(raw["config"])).load_state_dict(state, strict=True)
    except Exception as exc:  # torch and the head raise many types
        raise SystemExit(f"export: {option} {path} is not a {what} file "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:300]})") from None
    return config, state


@dataclass(frozen=True)
class BatchNormRecalibration:
    """What ``--recalibrate-bn`` draws: ``patches`` training patches of the experiment preset
    ``recipe`` (its ``data`` block, seeded by ``seed``; None: ``train.yaml`` alone) with the
    further Hydra ``overrides``, ``batch_size`` a BatchNorm batch, dropout on or off
    (:func:`~normalstitch.models.batchnorm.recalibrate_batchnorm`)."""

    patches: int
    recipe: str | None = "v3_model"
    seed: int = 7
    batch_size: int = 64
    dropout: bool = False
    overrides: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.patches < self.batch_size or self.batch_size < 2:
            raise SystemExit(f"export: --recalibrate-bn needs at least one batch of >= 2 patches "
                             f"(got {self.patches} patches, batch size {self.batch_size})")


def training_patches(recalibration: BatchNormRecalibration, patch_size: int) -> Iterator[torch.Tensor]:
    """(B, K, 3) batches of the recipe's training patches, ``recalibration.patches`` in all.

    The patches are drawn by the datamodule's own seeded generators; torch's global generator
    is seeded too (it drives dropout, when ``dropout`` is on), so an export is reproducible.

    Raises:
        SystemExit: the recipe's patches are not ``patch_size`` points (the network's K).
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from normalstitch.train import _instantiate
    from normalstitch.utils.config import register_resolvers

    register_resolvers()
    GlobalHydra.instance().clear()
    conf_dir = Path(__file__).resolve().parent / "conf"
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        recipe = [] if recalibration.recipe is None else [f"+experiment={recalibration.recipe}"]
        cfg = compose("train", overrides=[*recipe, *recalibration.overrides,
                                          f"seed={recalibration.seed}",
                                          f"data.batch_size={recalibration.batch_size}"])
    GlobalHydra.instance().clear()
    if int(cfg.data.patch_size) != patch_size:
        raise SystemExit(f"export: --recipe {recalibration.recipe} draws {cfg.data.patch_size}-point "
                         f"patches; the network's are {patch_size}")
    data = _instantiate(cfg.data)
    torch.manual_seed(recalibration.seed)
    data.setup("fit")
    left = recalibration.patches
    while left > 0:  # epochs of the loader until enough patches were drawn
        before = left
        for batch in data.train_dataloader():
            points = batch["points"][:left]
            if points.shape[0] < 2:  # BatchNorm needs two samples a batch
                return
            yield points
            left -= points.shape[0]
            if left <= 0:
                return
        if left == before:
            raise SystemExit(f"export: --recipe {recalibration.recipe} has no training patches")


#: The inference-only heads an export attaches: state-dict prefix -> the name errors use.
_HEAD_NAMES = {"cloud_fit": "cloud fit head", "wide_head": "wide fit head"}


def export_checkpoint(src: Path, dst: Path, inference: dict[str, Any] | None = None,
                      cloud_fit: tuple[dict[str, Any], dict[str, torch.Tensor]] | None = None,
                      cloud_fit_from_patch_head: bool = False,
                      recalibration: BatchNormRecalibration | None = None,
                      wide_head: tuple[dict[str, Any], dict[str, torch.Tensor]] | None = None,
                      ) -> dict:
    """Writes the slim checkpoint of ``src`` to ``dst`` (atomically) and returns it.

    ``cloud_fit``: a ``(config, state_dict)`` (:func:`read_cloud_fit`) attached as the
    checkpoint's cloud fit head, replacing any it had. ``cloud_fit_from_patch_head``: the
    network's patch fit head becomes its cloud fit head on network features
    (:func:`~normalstitch.models.cloud_fit.patch_head_as_cloud_fit`): the network is written
    without a patch head, so the stitch is its own normals and the head runs once per point.
    ``wide_head``: a ``(config, state_dict)`` (:func:`read_wide_head`) attached as the
    checkpoint's wide fit head (the learned weights of its refinement's wide fit), replacing
    any it had.

    Raises:
        CheckpointError: ``src`` is not a loadable normalstitch checkpoint, or the exported
            file does not reproduce the network's outputs.
    """
    check_destination(Path(src), Path(dst))
    # read once; the same checks users get from load_model
    raw = read_checkpoint(Path(src))
    model = model_from_checkpoint(raw, Path(src)).eval()
    hparams = copy.deepcopy(dict(raw["hyper_parameters"]))
    hparams["inference"] = _merge_inference(dict(hparams.get("inference") or {}), inference or {})
    export_info: dict[str, Any] = {"source": str(src)}
    if raw.get("normalstitch_export"):  # an exported file exported again keeps its history
        export_info["previous"] = copy.deepcopy(raw["normalstitch_export"])
    if recalibration is not None:
        from normalstitch.models.batchnorm import recalibrate_batchnorm

        patch_size = int(hparams["inference"].get("patch_size") or 256)
        seen = recalibrate_batchnorm(model.net, training_patches(recalibration, patch_size),
                                     dropout=recalibration.dropout, fit_head=False)
        export_info["batchnorm_recalibration"] = {**asdict(recalibration), "patches_seen": seen,
                                                  "overrides": list(recalibration.overrides)}
        current = model.state_dict()
        raw["state_dict"] = {k: current[k] for k in raw["state_dict"]}
    state = {k: v.detach().clone() for k, v in raw["state_dict"].items()}
    if cloud_fit_from_patch_head:
        from normalstitch.models.cloud_fit import patch_head_as_cloud_fit

        if cloud_fit is not None:
            raise SystemExit("export: --cloud-fit and --cloud-fit-from-patch-head exclude each other")
        if model.net.fit_head is None:
            raise SystemExit(f"export: {src} has no patch fit head to run on the cloud")
        cloud_fit = patch_head_as_cloud_fit(model.net.fit_head)
        state = {k: v for k, v in state.items() if not k.startswith("net.fit_head.")}
        hparams["net"] = {**dict(hparams["net"]), "fit_head": "none", "freeze_backbone": False}
    if cloud_fit is not None:
        from normalstitch.models.cloud_fit import check_network_width

        try:
            check_network_width(cloud_fit[0], model.net.feature_dim)
        except ValueError as exc:
            raise SystemExit(f"export: {src}: {exc}") from None
    # the inference-only heads to attach, each replacing any the source had
    heads = {name: head for name, head in (("cloud_fit", cloud_fit), ("wide_head", wide_head))
             if head is not None}
    for name, (config, head_state) in heads.items():
        hparams[name] = dict(config)
        state = {k: v for k, v in state.items() if not k.startswith(f"{name}.")}
        state.update({f"{name}.{k}": v.detach().clone() for k, v in head_state.items()})
    slim = {
        "state_dict": state,
        "hyper_parameters": hparams,
        "epoch": raw.get("epoch"),
        "global_step": raw.get("global_step"),
        "pytorch-lightning_version": raw.get("pytorch-lightning_version"),
        "normalstitch_export": export_info,
    }
    with atomic_path(dst) as tmp:
        torch.save(slim, tmp)
        again = load_model(tmp)
        probe = torch.randn(2, int(hparams["inference"].get("patch_size") or 64), 3,
                            generator=torch.Generator().manual_seed(0))
        # (a patch head moved to the cloud: the network's own outputs must be unchanged)
        a = model.predict_patches(probe, fit_head=not cloud_fit_from_patch_head)
        b = again.predict_patches(probe)
        if not all(torch.equal(x, y) for x, y in zip(a, b)):
            raise CheckpointError(f"export of {src}: the written file changes the outputs")
        written = again.state_dict()
        for name, (_, head_state) in heads.items():
            if not all(torch.equal(v, written[f"{name}.{k}"]) for k, v in head_state.items()):
                raise CheckpointError(f"export of {src}: the written {_HEAD_NAMES[name]} differs")
    return slim


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", help="a checkpoint written by normalstitch.train (or a shipped "
                                "model's name: default, fast, ...)")
    ap.add_argument("dst", type=Path, help="where the slim checkpoint goes")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help=f"inference default to change ({', '.join(INFERENCE_KEYS)})")
    ap.add_argument("--provenance", type=Path, default=None,
                    help="YAML file copied beside the output as <dst>.yaml")
    ap.add_argument("--cloud-fit", type=Path, default=None, dest="cloud_fit",
                    help="a cloud fit head (experiments/train_cloud_fit.py) to attach")
    ap.add_argument("--cloud-fit-from-patch-head", action="store_true",
                    help="run the network's patch fit head once on the stitched cloud instead "
                         "(on its stitched features; the network is written without it)")
    ap.add_argument("--wide-head", type=Path, default=None, dest="wide_head",
                    help="a wide fit head (experiments/train_wide_head.py) to attach: learned "
                         "weights for the refinement's wide fit")
    ap.add_argument("--recalibrate-bn", type=int, default=None, metavar="PATCHES",
                    dest="recalibrate_bn",
                    help="recompute the network's BatchNorm statistics from this many training "
                         "patches (e.g. 4096) with the final weights, dropout off")
    ap.add_argument("--recipe", default="v3_model",
                    help="experiment preset whose training data --recalibrate-bn draws from "
                         "(the shipped networks': v3_model; 'none': train.yaml's own data)")
    ap.add_argument("--recipe-override", action="append", default=[], metavar="KEY=VALUE",
                    dest="recipe_overrides", help="a Hydra override of that recipe (repeatable)")
    ap.add_argument("--recalibrate-seed", type=int, default=7, dest="recalibrate_seed")
    ap.add_argument("--recalibrate-dropout", action="store_true", dest="recalibrate_dropout",
                    help="run dropout as in training while recalibrating (off: as at inference)")
    args = ap.parse_args(argv)
    args.src = resolve_checkpoint(args.src)
    recalibration = (None if args.recalibrate_bn is None else BatchNormRecalibration(
        args.recalibrate_bn, None if args.recipe.lower() == "none" else args.recipe,
        args.recalibrate_seed, dropout=args.recalibrate_dropout,
        overrides=tuple(args.recipe_overrides)))
    check_destination(args.src, args.dst)
    sets = _parse_sets(args.set)
    cloud_fit = read_cloud_fit(args.cloud_fit) if args.cloud_fit is not None else None
    wide_head = read_wide_head(args.wide_head) if args.wide_head is not None else None
    if args.provenance is not None:
        # before writing anything: a missing or unparsable provenance must not leave a
        # checkpoint shipped without it
        if not args.provenance.is_file():
            raise SystemExit(f"export: --provenance {args.provenance} does not exist")
        try:
            OmegaConf.load(args.provenance)
        except Exception as exc:  # yaml raises several types
            raise SystemExit(f"export: --provenance {args.provenance} is not valid YAML "
                             f"({type(exc).__name__}: {exc})") from None
    slim = export_checkpoint(args.src, args.dst, sets, cloud_fit, args.cloud_fit_from_patch_head,
                             recalibration, wide_head)
    if args.provenance is not None:
        with atomic_path(args.dst.with_suffix(".yaml")) as tmp:
            shutil.copyfile(args.provenance, tmp)
    size = args.dst.stat().st_size / 2**20
    print(f"wrote {args.dst} ({size:.2f} MiB, step {slim['global_step']}, "
          f"inference {slim['hyper_parameters']['inference']})")


if __name__ == "__main__":
    main()
