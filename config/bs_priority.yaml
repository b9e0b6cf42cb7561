# The paper's scenario with the BS-clean (BCP) stage weighted toward the BS's own detection test.
#
# With Table I's weights the proposed design deceives Eve (P(dummy) ~ 0.95) but the dummy peak it
# plants is in the BS's map too (the echo maps are proportional), so the BS's threshold
# (mean + 2 std over everything outside the true-bin guard) rises above the true bin: P_D ~ 0.1-0.2.
# Raising lambda_BS,thr and relaxing the EDD-preserve levels trades some deception for BS
# detection: P_D >= 0.94 with P(dummy) ~ 0.6 > P(true) ~ 0.22 at every rho (README).
extends: paper.yaml
optimizer:
  weights:
    lambda_bs_thr: 5.0
  preserve: {margin: 0.3, dominance: 0.3, threshold: 0.3, peak: 0.3}
