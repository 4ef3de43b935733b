"""Choose the stitching strategy and the guided-refinement defaults on *training-split* clouds.

    .venv/bin/python experiments/choose_refine.py                       # shipped model
    .venv/bin/python experiments/choose_refine.py --meshes angle-block cycloidal --points 100000

Evaluates one network pass per cloud through ``normalstitch.evaluate`` with many inference
variants at once (``select``, ``mean``, and ``mean`` + plane / jet / auto refinement over a
grid of ``tau`` and ``threshold``), on meshes of ``meshes/train`` in all six PCPNet
categories. The defaults in ``conf/stitch/default.yaml`` were picked from this table:
never from meshes/val, which is only reported on (``evaluate data=meshes``). The CAD-like
parts of meshes/train are the default here: the shipped v1 model never trained on them.
Writes the usual evaluate outputs (results.md, per_shape.csv) to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
CATEGORIES = ("none", "low", "med", "high", "gradient", "stripes")


def variant_grid() -> dict[str, dict]:
    """``{name: {"strategy", "refine"}}``: the strategies and the refinement grid."""
    grid: dict[str, dict] = {
        "select": {"strategy": "select", "refine": "none"},
        "mean": {"strategy": "mean", "refine": "none"},
    }
    for tau in (0.05, 0.1):
        grid[f"mean+plane t{tau}"] = {"strategy": "mean", "refine": {"mode": "plane", "tau": tau}}
        grid[f"mean+jet t{tau}"] = {"strategy": "mean", "refine": {"mode": "jet", "tau": tau}}
        for threshold in (0.08, 0.12, 0.15, 0.2, 0.3):
            grid[f"mean+auto t{tau} h{threshold}"] = {
                "strategy": "mean",
                "refine": {"mode": "auto", "tau": tau, "threshold": threshold, "order": 2},
            }
    for threshold in (0.05, 0.08, 0.1):
        grid[f"mean+auto jet t0.05 h{threshold}"] = {
            "strategy": "mean",
            "refine": {"mode": "auto", "tau": 0.05, "threshold": threshold, "order": 2,
                       "gate": "jet", "gate_quantile": 0.25},
        }
    grid["mean+auto(plane) t0.05 h0.15"] = {
        "strategy": "mean", "refine": {"mode": "auto", "tau": 0.05, "threshold": 0.15, "order": 1},
    }
    return grid


def compose_config(ckpt: str | None, meshes: list[str], points: int, out: Path,
                   categories: list[str] = CATEGORIES):
    """The ``evaluate`` config of this experiment: ``meshes/train`` clouds, every variant.

    ``evaluate`` scores its ``val`` source, so that source is pointed at ``meshes/train``
    and sampled as the training split was when this table was first made (``data.seed``,
    i.e. evaluate's ``seed`` 0, and ``data.points_per_shape``): the same clouds as the
    committed results, none of them from meshes/val.
    """
    overrides = [
        "data=meshes", "renders=false", "baselines=null",
        "data.val_source.root=${data.meshes_root}/train",
        "data.val_source.seed=${data.seed}",
        "data.val_source.num_points=${data.points_per_shape}",
        f"data.val_categories=[{','.join(categories)}]",
        f"data.points_per_shape={points}",
        f"+data.val_source.names=[{','.join(meshes)}]",
        f"output_dir={out}",
    ]
    if ckpt:
        overrides.append(f"ckpt={ckpt}")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=overrides)
    OmegaConf.set_struct(cfg, False)
    cfg.variants = variant_grid()
    return cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", default=None, help="checkpoint (default: the shipped model)")
    ap.add_argument("--meshes", nargs="+", default=["angle-block", "cycloidal", "featuretype"],
                    help="meshes of meshes/train to use")
    ap.add_argument("--points", type=int, default=100_000, help="points per cloud (PCPNet: 100k)")
    ap.add_argument("--categories", nargs="+", default=list(CATEGORIES),
                    help="PCPNet categories (default: all six)")
    ap.add_argument("--out", type=Path, default=Path("outputs/choose_refine"))
    args = ap.parse_args()

    from normalstitch.evaluate import evaluate

    evaluate(compose_config(args.ckpt, args.meshes, args.points, args.out, args.categories))


if __name__ == "__main__":
    main()
