# A delay-Doppler statistic D(l_tau, f) = |A(l_tau, f)|^2 of one CPI (docs/model.md §5).

std_msgs/Header header      # stamp = simulated end time of the CPI
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                  # coherent processing interval index, 0-based
string observer             # "bs" | "eve"
uint32 observer_index       # Eve: grid point index; BS: 0
string design_id            # design in force during the CPI
int32[] delays              # delay axis, pulse lags l_tau, length n_delay
float64[] dopplers_hz       # Doppler axis [Hz], length n_doppler
float64[] power             # D [W, linear], n_delay x n_doppler row-major
bool complete               # false if pulses of the CPI were lost (map formed from fewer)
uint32 pulses_used          # number of pulses that entered the map
string reference            # the matched filter's reference: "code" (s_ref = sqrt(P_sen) c) | "direct" (Eve's direct-path samples) | "aware" (the BS's trajectory-aware g[l] c)
