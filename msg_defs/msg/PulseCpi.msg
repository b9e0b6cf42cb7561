# Every transmitted pulse of one CPI at once (the CPI transport, docs/ros.md "Transports"): the
# CPI's L Pulse messages in one, the pulse axis outermost; the same values, pulse by pulse.

std_msgs/Header header      # stamp = simulated time of pulse 0, cpi*L*T_r (pulse l: + l*T_r)
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                  # coherent processing interval index, 0-based
uint32 n_pulses             # pulses per CPI, L
string design_id            # design used to form x
ComplexArray x              # transmitted vectors x[l], shape [L, N_tx], amplitude [sqrt(W)]
ComplexArray dl_symbols     # DL symbols s_k[l], shape [L, K_dl], unit power
ComplexArray ul_symbols     # UL symbols x_ul,j[l], shape [L, K_ul] or [L, 0] (not drawn), unit power
MAStateCpi state            # antenna positions at every pulse
