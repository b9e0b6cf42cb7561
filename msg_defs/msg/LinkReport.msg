# Downlink link quality of one CPI, measured by the UE receivers and predicted by the design.
# The measurement estimates the design's per-pulse SINR (eq. (5)) averaged over the CPI
# (docs/model.md §10): the per-pulse effective channels from the design, the UL interference +
# noise floor measured on the CPI's samples. Empty measured lists: no estimate (fewer than 2
# complete pulses, or the design was not received).

std_msgs/Header header          # stamp = simulated end time of the CPI
string run_id                   # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                      # coherent processing interval index, 0-based
string design_id                # design in force during the CPI
float64[] sinr_dl_measured      # [linear] per DL user k, measured per-pulse SINR averaged over the CPI, length K_dl
float64[] sinr_dl_min_pulse     # [linear] per DL user k, smallest per-pulse measured SINR, length K_dl
float64[] sinr_dl_design        # [linear] per DL user k, closed-form SINR of the design (min over pulses), length K_dl
bool complete                   # false if pulses of the CPI were lost
float64[] sinr_dl_measured_se   # [linear] per DL user k, standard error of sinr_dl_measured (delta method), length K_dl
float64[] sinr_dl_design_mean   # [linear] per DL user k, closed-form SINR of the design (mean over pulses), length K_dl
float64[] floor_dl_measured_w   # [W] per DL user k, measured UL interference + noise power, length K_dl
