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
# (ours has no feed-forward by default; docs/model.md). `ablation_column=full,full_fit`
# adds the learned fit (issue 30): the full network with a jet fit head on its per-point
# features (model.net.fit_head=jet, docs/model.md "The fit head"), trained with it from the
# start, against the same network without. One sweep key, not a product of variant x width
# x head, so no job trains the same network twice.
defaults: [base/paper_tables, _self_]
task_name: ablation
tags: [ablation]
ablation_column: full
ablation_columns:
  basic: {variant: basic, feedforward_dim: 0, fit_head: none}
  multi_branch: {variant: multi_branch, feedforward_dim: 0, fit_head: none}
  full: {variant: full, feedforward_dim: 0, fit_head: none}
  full_authors: {variant: full, feedforward_dim: 2048, fit_head: none}
  full_fit: {variant: full, feedforward_dim: 0, fit_head: jet}
model:
  net:
    variant: ${ablation_columns.${ablation_column}.variant}
    feedforward_dim: ${ablation_columns.${ablation_column}.feedforward_dim}
    fit_head: ${ablation_columns.${ablation_column}.fit_head}
hydra:
  sweeper:
    params:
      ablation_column: basic,multi_branch,full
