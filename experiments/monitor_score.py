"""The training monitor's score of any checkpoint: stitched validation of a preset, no training.

    .venv/bin/python experiments/monitor_score.py src/normalstitch/pretrained/default.ckpt
    .venv/bin/python experiments/monitor_score.py RUN/checkpoints/last.ckpt --experiment default_model

Composes ``+experiment=NAME`` exactly as ``normalstitch.train`` would (same validation
clouds, patch sets and stitching settings), loads the checkpoint's weights into the
model (``train.init_weights``) and runs Lightning's ``validate``: the number is the one the
run's ``val/rmse_avg`` curve would show for those weights, so a run that starts from a
checkpoint (``init_from``) can be compared with its starting point. Prints every
``val/rmse*`` value; ``--json PATH`` also writes every logged ``val/`` value there (per
shape included) and every scored point's angle error (for paired comparisons of
checkpoints), ``--threads N`` limits torch's threads.

A monitor at the benchmark's density, scored on a sample of points (``data.val_scored_points``):

    .venv/bin/python experiments/monitor_score.py CKPT --experiment default_model \
        data.val_points_per_shape=100000 data.val_scored_points=64
"""

from __future__ import annotations

import argparse
from pathlib import Path

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ckpt", type=Path, help="a full or slim normalstitch checkpoint")
    ap.add_argument("--experiment", default="default_model",
                    help="the preset whose monitor to run ('' composes train.yaml alone)")
    ap.add_argument("--json", type=Path, default=None, help="write every val/ value here")
    ap.add_argument("--threads", type=int, default=None, help="torch threads")
    ap.add_argument("overrides", nargs="*", help="extra Hydra overrides")
    args = ap.parse_intermixed_args()  # overrides may follow the options

    import json
    import time

    import torch

    if args.threads:
        torch.set_num_threads(args.threads)

    import hydra
    import lightning as L
    from hydra import compose, initialize_config_dir
    from hydra.core.hydra_config import HydraConfig

    import normalstitch  # noqa: F401  (registers the config resolvers)
    from normalstitch.train import init_weights

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        preset = [f"+experiment={args.experiment}"] if args.experiment else []
        cfg = compose("train", overrides=[*preset, "logger=[]",
                                          "callbacks.model_checkpoint=null", "callbacks.progress_bar=null",
                                          *args.overrides],
                      return_hydra_config=True)
    HydraConfig().set_config(cfg)
    L.seed_everything(cfg.seed, workers=True)
    datamodule = hydra.utils.instantiate(cfg.data)
    model = hydra.utils.instantiate(cfg.model)
    init_weights(model, args.ckpt)
    instantiated = hydra.utils.instantiate(cfg.callbacks)
    callbacks = [c for c in instantiated.values() if c is not None]
    stitch_eval = instantiated["stitch_eval"]
    trainer = L.Trainer(accelerator="cpu", devices=1, logger=False, callbacks=callbacks,
                        enable_progress_bar=False, precision=cfg.trainer.precision)
    t0 = time.perf_counter()
    trainer.validate(model, datamodule=datamodule)
    seconds = time.perf_counter() - t0
    metrics = {k: float(v) for k, v in sorted(trainer.callback_metrics.items())}
    for key, value in metrics.items():
        if key.startswith("val/rmse") and "/shape/" not in key:
            print(f"{key:<24s} {value:8.3f}")
    patches = sum(ps.num_patches for ps in datamodule.val_patch_sets)
    print(f"{len(datamodule.val_shapes)} clouds, {patches} patches, validate {seconds:.0f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"ckpt": str(args.ckpt), "experiment": args.experiment,
                                         "overrides": args.overrides, "patches": patches,
                                         "validate_s": seconds, "metrics": metrics,
                                         # per shape: the scored points and their angle
                                         # errors (paired comparisons of checkpoints)
                                         "points": {
                                             name: {"eval_idx": r["eval_idx"].tolist(),
                                                    "angles": r["angles"].tolist()}
                                             for name, r in stitch_eval.last_results.items()}},
                                        indent=1))


if __name__ == "__main__":
    main()
