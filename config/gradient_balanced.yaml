# The gradient design method with EDD weighted toward Eve's detector statistics.
#
# With Table I's weights EDD values Psi_E 30-100x more than the Delta terms (lambda_e_dom 0.03,
# lambda_e_thr 0.01, lambda_e_pk 0.03), and the gradient method - which climbs Psi_E much further
# than the paper's AO (10.8 vs 9.3 at rho = 0.5) - trades Delta_thr / Delta_pk for it (5.8 / 0.63
# vs 6.5 / 0.69). These weights keep most of the Psi_E gain and lift the Delta metrics above the
# paper design's (rho = 0.5, seed 42: Psi_E 10.6, Delta dom/thr/pk 0.598 / 6.92 / 0.691 against
# 9.32, 0.591 / 6.46 / 0.686; benchmarks/bench_design.py, docs/optimizer_methods.md).
#   maisac --config config/gradient_balanced.yaml optimize --rho 0.5 -o d.npz
extends: paper.yaml
optimizer:
  method: gradient
  weights:
    lambda_e_dom: 2.0
    lambda_e_thr: 2.0
    lambda_e_pk: 10.0
