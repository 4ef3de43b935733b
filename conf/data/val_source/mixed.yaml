# Held-out analytic shapes, plus meshes/val clouds when a preset sets sources.meshes (e.g.
# conf/experiment/default_model_v2.yaml); a part set to null is left out (CombinedSource).
defaults:
  - synthetic@sources.analytic
  - _self_
_target_: normalstitch.data.sources.CombinedSource
sources:
  meshes: null
