# The paper's stitching: each point keeps its highest distance-weight x expert-weight
# candidate, no refinement. Used by the ablation presets so they reproduce the paper.
defaults:
  - default
  - _self_

strategy: select
refine:
  mode: none
