# Movable-antenna state at one pulse: positions of every transmit and receive antenna.
# Positions are in the BS frame (BS at the origin, arrays in the plane z = 0), docs/model.md §2.

std_msgs/Header header      # stamp = simulated time of the pulse; frame_id = "bs"
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                  # coherent processing interval index, 0-based
uint32 pulse                # pulse index l within the CPI, 0 .. n_pulses-1
string design_id            # design these positions come from
float64[] tx_positions_m    # [m] N_tx x 3 row-major (x, y, z per antenna)
float64[] rx_positions_m    # [m] N_rx x 3 row-major (x, y, z per antenna)
uint32 n_tx                 # number of transmit antennas N_tx (len(tx_positions_m) == 3 n_tx)
uint32 n_rx                 # number of receive antennas N_rx (len(rx_positions_m) == 3 n_rx)
