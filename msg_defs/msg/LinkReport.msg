# Downlink link quality of one CPI, measured by the UE receivers and predicted by the design.

std_msgs/Header header          # stamp = simulated end time of the CPI
string run_id                   # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                      # coherent processing interval index, 0-based
string design_id                # design in force during the CPI
float64[] sinr_dl_measured      # [linear] per DL user k, measured SINR averaged over the CPI, length K_dl
float64[] sinr_dl_min_pulse     # [linear] per DL user k, smallest per-pulse measured SINR, length K_dl
float64[] sinr_dl_design        # [linear] per DL user k, closed-form SINR of the design (min over pulses), length K_dl
bool complete                   # false if pulses of the CPI were lost
