# `python -m normalstitch.evaluate variants=core`: the paper's select, the plain weighted
# mean and the shipped default (mean + the jet-gated refinement), from one network pass
# per cloud; what the patch-mode comparison (experiments/results/README.md) reports.
select: {strategy: select, refine: none}
mean: {strategy: mean, refine: none}
mean+auto jet h0.08: {strategy: mean, refine: {mode: auto, tau: 0.05, threshold: 0.08, order: 2, gate: jet}}
