# @package _global_
# The whole ablation table in one call (one job per column, then the report):
#
#   python -m normalstitch.train -m +experiment=ablation [scale=paper trainer=gpu]
#   python -m normalstitch.report outputs/ablation/multiruns/<date> --out ablation.md
#
# Each job equals the matching single-column preset (ablation_basic / _experts /
# _aggregation). `ablation_column=basic,multi_branch,full,full_authors task_name=ablation_authors`
# adds "Multi-Branch + Aggregation" with the authors' layer: a full transformer encoder layer
# whose 2048-wide feed-forward block holds about 0.8 M of the authors' 1.94 M parameters
# (ours has no feed-forward by default; docs/model.md). One sweep key, not a product of
# variant x width, so no job trains a network without attention twice.
defaults: [base/paper_tables, _self_]
task_name: ablation
tags: [ablation]
ablation_column: full
ablation_columns:
  basic: {variant: basic, feedforward_dim: 0}
  multi_branch: {variant: multi_branch, feedforward_dim: 0}
  full: {variant: full, feedforward_dim: 0}
  full_authors: {variant: full, feedforward_dim: 2048}
model:
  net:
    variant: ${ablation_columns.${ablation_column}.variant}
    feedforward_dim: ${ablation_columns.${ablation_column}.feedforward_dim}
hydra:
  sweeper:
    params:
      ablation_column: basic,multi_branch,full
