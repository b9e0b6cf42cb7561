# What one receiver observes at one pulse l (after the channel, with noise).
#
# samples, by observer:
#   "bs"  : raw received vector y[l] over the receive array, shape [N_rx]
#   "eve" : Eve's scalar observation y_E[l], shape [1]
#   "ue"  : DL user k's scalar reception y_k[l], shape [1]
# combined: the scalar the DD statistic is formed from, shape [1]:
#   "bs"  : u_BS[l]^H y[l] with the target-matched combiner u_BS[l] = a_r / ||a_r|| (docs/model.md §5)
#   "eve", "ue" : equal to samples
# reference: the observer's own reference channel (docs/model.md §9):
#   "eve" : her direct-path sample r_E[l] = g_BE a_t^H(P_t[l]; u_E) x[l] + n_ref[l], shape [1]
#           (what a reference-channel Eve correlates with instead of the probing code)
#   "bs", "ue" : none, shape [0]
# Amplitudes in [sqrt(W)].

std_msgs/Header header          # stamp = simulated time of the pulse
string run_id                   # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                      # coherent processing interval index, 0-based
uint32 pulse                    # pulse index l within the CPI, 0 .. n_pulses-1
uint32 n_pulses                 # pulses per CPI, L
string observer                 # "bs" | "eve" | "ue"
uint32 observer_index           # Eve: grid point index (0 .. 15, row-major); UE: DL user index k; BS: 0
float64[] observer_position_m   # [m] observer position (x, y, z), length 3
ComplexArray samples            # raw observation (see above)
ComplexArray combined           # combined scalar (see above), shape [1]
string design_id                # design in force at this pulse
ComplexArray reference         # Eve's direct-path reference sample (see above); [0] for the others
