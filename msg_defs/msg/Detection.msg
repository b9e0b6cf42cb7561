# The decision of one detector on one DD map (docs/model.md §6).

std_msgs/Header header      # stamp = simulated end time of the CPI
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                  # coherent processing interval index, 0-based
string detector             # detector name, e.g. "paper", "ca_cfar", "os_cfar", "argmax"
string observer             # "bs" | "eve"
string outcome              # "true" | "dummy" | "other" | "none"
int32 delay_index           # index into the DD map's delay axis of the decision; -1 for none
int32 doppler_index         # index into the DD map's Doppler axis of the decision; -1 for none
int32 delay_lag             # delay of the decision [pulse lags]; 0 when outcome is "none"
float64 doppler_hz          # Doppler of the decision [Hz]; 0 when outcome is "none"
float64 threshold           # detection threshold [W, linear]; for CFAR the one at the decided bin
float64 peak                # map power at the decided bin [W, linear] (map maximum when "none")
uint32[] detected_cells     # every detected bin, flattened pairs (delay_index, doppler_index, ...)
bool complete               # false if the map was formed from an incomplete CPI
string reference            # reference of the map decided on: "code" | "direct" | "aware" (as DDMap.reference)
