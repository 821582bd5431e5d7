#!/bin/sh
# The DMC-vision comparison of two published methods, DreamerV3 and DrQ-v2, from the files beside this folder
# alone (and, in tables_with_paper/, beside the paper's four methods from results/paper/);
# run from the repository root: sh results/published/dmc_vision/rebuild.sh
# (tests/analysis/test_published_vision.py runs these lines on HEAD's files and compares the .md/.csv outputs).
set -e
md-bench tables results/published/dmc_vision-dreamerv3.json.gz results/published/dmc_vision-drqv2.json.gz --thresholds 90,75 --out results/published/dmc_vision/tables
md-bench tables results/published/dmc_vision-dreamerv3.json.gz results/published/dmc_vision-drqv2.json.gz --thresholds 90,75 --max-of best --out results/published/dmc_vision/tables_best_max
md-bench tables paper results/published/dmc_vision-dreamerv3.json.gz results/published/dmc_vision-drqv2.json.gz --label "2:dreamerv3=DreamerV3 (published)" --thresholds 90,75 --out results/published/dmc_vision/tables_with_paper
md-bench plots results/published/dmc_vision-dreamerv3.json.gz results/published/dmc_vision-drqv2.json.gz --label "dreamerv3=DreamerV3 (published)" --out results/published/dmc_vision/plots
