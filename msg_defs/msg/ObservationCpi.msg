# What one receiver observes at every pulse of one CPI at once (the CPI transport, docs/ros.md
# "Transports"): the CPI's L Observation messages of that receiver in one, the pulse axis
# outermost; the fields mean what they mean in Observation.msg.

std_msgs/Header header          # stamp = simulated time of pulse 0, cpi*L*T_r (pulse l: + l*T_r)
string run_id                   # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                      # coherent processing interval index, 0-based
uint32 n_pulses                 # pulses per CPI, L
string observer                 # "bs" | "eve" | "ue"
uint32 observer_index           # Eve: grid point index (row-major); UE: DL user index k; BS: 0
float64[] observer_position_m   # [m] observer position (x, y, z) during the CPI, length 3
ComplexArray samples            # raw observations, shape [L, N] (N: N_rx for "bs", 1 otherwise)
ComplexArray combined           # combined scalars, shape [L]
string design_id                # design in force during the CPI
ComplexArray reference          # Eve's direct-path reference samples, shape [L]; [0] for the others
