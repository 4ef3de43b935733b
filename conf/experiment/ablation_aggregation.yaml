# @package _global_
# Ablation table, column "Ours (Multi-Branch + Aggregation)": the full network.
defaults: [base/paper_tables, _self_]
task_name: ablation_aggregation
tags: [ablation, full]
model: {net: {variant: full}}
