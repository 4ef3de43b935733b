# The training meshes and the analytic training shapes as one source (CombinedSource).
defaults:
  - meshes@sources.meshes
  - synthetic@sources.analytic
  - _self_
_target_: normalstitch.data.sources.CombinedSource
