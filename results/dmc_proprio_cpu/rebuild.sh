#!/bin/sh
# Every table and figure of results/dmc_proprio_cpu/ from the committed run files and the published
# DreamerV3 proprio curves alone; run from the repository root: sh results/dmc_proprio_cpu/rebuild.sh
# (tests/training/test_dmc_proprio_cpu.py runs these lines on HEAD's files and compares the outputs).
set -e
md-bench tables results/dmc_proprio_cpu/runs results/published/dmc_proprio-dreamerv3.json.gz --tasks dmc-proprio-cpu --max-steps 50k --thresholds 90,80 --at 10k,20k,30k,40k,50k --at-hits "DreamerV3 (published)" --label "2:dreamerv3=DreamerV3 (published)" --out results/dmc_proprio_cpu/tables
md-bench tables results/dmc_proprio_cpu/runs results/published/dmc_proprio-dreamerv3.json.gz --tasks dmc-proprio-cpu --max-steps 50k --thresholds 90,80 --at-hits "DreamerV3 (published)" --max-of "DreamerV3 (published)" --label "2:dreamerv3=DreamerV3 (published)" --out results/dmc_proprio_cpu/tables_published_max
md-bench tables results/dmc_proprio_cpu/runs results/published/dmc_proprio-dreamerv3.json.gz --tasks dmc-proprio-cpu --max-steps 50k --thresholds 90,80 --max-of best --label "2:dreamerv3=DreamerV3 (published)" --out results/dmc_proprio_cpu/tables_best_max
md-bench tables results/dmc_proprio_cpu/runs results/published/dmc_proprio-dreamerv3.json.gz --tasks dmc-proprio-cpu --max-steps 50k --thresholds 90,80 --na budget --label "2:dreamerv3=DreamerV3 (published)" --out results/dmc_proprio_cpu/tables_na_budget
md-bench tables results/dmc_proprio_cpu/runs --curve eval --tasks dmc-proprio-cpu --thresholds 90,80 --at 15k,50k --out results/dmc_proprio_cpu/tables_eval
md-bench plots results/dmc_proprio_cpu/runs results/published/dmc_proprio-dreamerv3.json.gz --tasks dmc-proprio-cpu --max-steps 50k --label "2:dreamerv3=DreamerV3 (published)" --out results/dmc_proprio_cpu/plots
