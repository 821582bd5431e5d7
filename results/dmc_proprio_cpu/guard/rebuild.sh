#!/bin/sh
# Issue 26's guard table and its return and speedup tables (md vs md_guarded on cup_catch, dmc-proprio-cpu,
# 3 seeds each, our DreamerV3 as the reference) from the committed run files and the published DreamerV3
# proprio curves alone; run from the repository root: sh results/dmc_proprio_cpu/guard/rebuild.sh
# (tests/analysis/test_committed_dmc_proprio_cpu.py runs these lines on HEAD's files and compares the outputs).
set -e
md-bench guards results/dmc_proprio_cpu/runs results/dmc_proprio_cpu/guard/runs --tasks cup_catch --out results/dmc_proprio_cpu/guard/guards
md-bench tables results/dmc_proprio_cpu/runs results/dmc_proprio_cpu/guard/runs results/published/dmc_proprio-dreamerv3.json.gz --tasks cup_catch --max-steps 50k --thresholds 90,80 --at 10k,20k,30k,40k,50k --label "3:dreamerv3=DreamerV3 (published)" --out results/dmc_proprio_cpu/guard/tables
md-bench tables results/dmc_proprio_cpu/runs results/dmc_proprio_cpu/guard/runs --curve eval --tasks cup_catch --thresholds 90,80 --at 15k,50k --out results/dmc_proprio_cpu/guard/tables_eval
