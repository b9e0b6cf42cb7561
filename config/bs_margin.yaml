# The paper's scenario with the BS-clean (BCP) stage weighted more toward the BS's threshold excess.
#
# With Table I's weights the proposed design meets SINR_BS >= 4 with almost no margin (the AO spends
# the rest on Eve), and the BS detector of the paper's §V (mean + 2 std outside both guards) detects
# the target in about 90 % of the CPIs: 0.87-0.93 over the rho sweep. Weighting Theta_BS 100x more
# in BCP (lambda_BS,thr 0.05 -> 5) buys a BS margin at a small cost in deception (README,
# "Reproducing the paper"; benchmarks/bs_tradeoff.py prints the trade-off at rho = 0.5).
extends: paper.yaml
optimizer:
  weights:
    lambda_bs_thr: 5.0
