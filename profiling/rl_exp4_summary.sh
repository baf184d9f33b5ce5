#!/usr/bin/env bash
# Experiment 4 in one table and one figure, from the committed runs: the latest run of each of the six cases
# (M in {0, 9} x r0 in {0.08, 0.12, 0.16}; rl_exp4_h100.md says which session made each). Writes
# profiling/results/rl_exp4_summary.md (rl_table.py) and rl_exp4_summary.png (plots/rl_curves.py; needs matplotlib).
# After a new run of a case, point its line below at the new metrics.csv and run this again.
set -euo pipefail
cd "$(dirname "$0")/results"
cases=(
  "M9, r0 0.08 m=rl_exp4_session35_h100/m9_r8/metrics.csv"
  "M9, r0 0.12 m=rl_exp4_session31_h200/m9_r12/metrics.csv"
  "M9, r0 0.16 m=rl_exp4_session34_h100/m9_r16/metrics.csv"
  "M0, r0 0.08 m=rl_exp4_session38_h200/m0_r8/metrics.csv"
  "M0, r0 0.12 m=rl_exp4_session43_h200/m0_r12/metrics.csv"
  "M0, r0 0.16 m=rl_exp4_session44_h200/m0_r16/metrics.csv"
)
py=${PYTHON:-python3}
{
  echo "Experiment 4, the latest run of each case (made by \`profiling/rl_exp4_summary.sh\`; the runs: \`rl_exp4_h100.md\`)."
  echo
  $py ../rl_table.py "${cases[@]}"
} > rl_exp4_summary.md
$py ../plots/rl_curves.py rl_exp4_summary.png "Experiment 4: SAC against the linear + U-Net integrator" "${cases[@]}"
echo "rl_exp4_summary.sh: wrote profiling/results/rl_exp4_summary.md and rl_exp4_summary.png"
