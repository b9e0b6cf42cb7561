# The DL data symbols of one CPI, as the DL users' receivers know them: ue_rx measures each
# user's SINR data-aided, with these symbols as the known reference (docs/model.md §4). Published by
# bs_tx once per CPI, before the CPI's pulses; the same symbols ride in every Pulse as ground
# truth.

std_msgs/Header header      # stamp = simulated start time of the CPI
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
string design_id            # design in force during the CPI
uint32 cpi                  # coherent processing interval index, 0-based
bool design_held            # true: the CPI goes out with the design in force because its replan missed
                            # optimizer.replan_deadline_s (Design.held)
ComplexArray symbols        # DL symbols s_k[l], shape [L, K_dl] (row l = pulse l), unit-power QPSK
