# One transmitted pulse x[l] = W s[l] + s_sen c[l] and the emulator's ground truth for it.
# The symbols are ground truth, not known to real receivers (the DL users' receivers get
# theirs per CPI from DlReference); the channel propagates x (docs/model.md §4).

std_msgs/Header header      # stamp = simulated time of the pulse (cpi*L + l) * T_r
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                  # coherent processing interval index, 0-based
uint32 pulse                # pulse index l within the CPI, 0 .. n_pulses-1
uint32 n_pulses             # pulses per CPI, L
string design_id            # design used to form x[l]
ComplexArray x              # transmitted vector x[l], shape [N_tx], amplitude [sqrt(W)]
ComplexArray dl_symbols     # DL symbols s_k[l] drawn for this pulse, shape [K_dl], unit power
ComplexArray ul_symbols     # UL symbols x_ul,j[l] drawn for this pulse, shape [K_ul], unit power
MAState state               # antenna positions at this pulse
