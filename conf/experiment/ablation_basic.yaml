# @package _global_
# Ablation table, column "Ours (Basic)": residual DGCNN with one regression branch, at the
# paper's K=1024, M=1152 (the `large` row; scaled down by `scale=cpu`, the default).
defaults: [base/paper_tables, _self_]
task_name: ablation_basic
tags: [ablation, basic]
model: {net: {variant: basic}}
