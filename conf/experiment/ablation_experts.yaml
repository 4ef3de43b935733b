# @package _global_
# Ablation table, column "Ours (Multi-Branch)": three planar experts, no aggregation layer.
defaults: [base/paper_tables, _self_]
task_name: ablation_experts
tags: [ablation, multi_branch]
model: {net: {variant: multi_branch}}
