# Movable-antenna state at every pulse of one CPI at once (the CPI transport, docs/ros.md
# "Transports"): the CPI's L MAState messages in one, the pulse axis outermost.
# Positions are in the BS frame (BS at the origin, arrays in the plane z = 0), docs/model.md §2.

std_msgs/Header header      # stamp = simulated time of pulse 0, cpi*L*T_r (pulse l: + l*T_r); frame_id = "bs"
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                  # coherent processing interval index, 0-based
uint32 n_pulses             # pulses per CPI, L
string design_id            # design these positions come from
float64[] tx_positions_m    # [m] L x N_tx x 3 row-major (pulse, antenna, x/y/z)
float64[] rx_positions_m    # [m] L x N_rx x 3 row-major
uint32 n_tx                 # number of transmit antennas N_tx (len(tx_positions_m) == 3 L n_tx)
uint32 n_rx                 # number of receive antennas N_rx (len(rx_positions_m) == 3 L n_rx)
