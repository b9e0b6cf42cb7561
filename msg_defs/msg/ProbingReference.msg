# The probing code of one CPI, known to the BS and to Eve (docs/model.md §4). The sensing reference is
# s_ref[l] = sensing_norm * code[l].

std_msgs/Header header      # stamp = simulated start time of the CPI
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
string design_id            # design the code belongs to
uint32 cpi                  # coherent processing interval index, 0-based
bool design_held            # true: the CPI goes out with the design in force because its replan missed
                            # optimizer.replan_deadline_s (Design.held)
ComplexArray code           # unit-modulus probing code c[l], shape [L]
float64 sensing_norm        # ||s_sen|| [sqrt(W)] = sqrt(P_sen)
float64 pri_s               # pulse repetition interval T_r [s]
