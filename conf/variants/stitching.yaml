# `python -m normalstitch.evaluate data=meshes variants=stitching`: the stitching strategies and
# guided refinements side by side, every column from the same network pass per cloud
# (experiments/results/README.md, "Inference accuracy"). Unset keys take the evaluate
# config's strategy/refine (null there: the checkpoint's). The refinement settings here
# are the neighbourhood of the defaults chosen on meshes/train clouds
# (experiments/choose_refine.py), not a search on the clouds this reports on.
select: {strategy: select, refine: none}
mean: {strategy: mean, refine: none}
mean+plane: {strategy: mean, refine: {mode: plane, tau: 0.1}}
mean+jet: {strategy: mean, refine: {mode: jet, tau: 0.1}}
mean+jet t0.05: {strategy: mean, refine: {mode: jet, tau: 0.05}}
mean+auto t0.05 h0.12: {strategy: mean, refine: {mode: auto, tau: 0.05, threshold: 0.12, order: 2}}
mean+auto t0.05 h0.15: {strategy: mean, refine: {mode: auto, tau: 0.05, threshold: 0.15, order: 2}}
mean+auto t0.05 h0.2: {strategy: mean, refine: {mode: auto, tau: 0.05, threshold: 0.2, order: 2}}
mean+auto t0.1 h0.15: {strategy: mean, refine: {mode: auto, tau: 0.1, threshold: 0.15, order: 2}}
# the jet gate (stitching/refine.py): a local noise level, the lower quartile of the
# neighbours' jet residuals, instead of each point's own plane-fit ratio
mean+auto jet h0.05: {strategy: mean, refine: {mode: auto, tau: 0.05, threshold: 0.05, order: 2, gate: jet}}
mean+auto jet h0.08: {strategy: mean, refine: {mode: auto, tau: 0.05, threshold: 0.08, order: 2, gate: jet}}
mean+auto jet h0.1: {strategy: mean, refine: {mode: auto, tau: 0.05, threshold: 0.1, order: 2, gate: jet}}
