# A complete design (any scheme), the message form of the design file (docs/model.md §8).
# Published transient-local: the current design is always available to late joiners.

std_msgs/Header header      # stamp = simulated time the design was issued
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
string design_id            # unique id of the design
string scheme               # "B1" | "B2" | "B3" | "proposed" | ...
float64 rho                 # receive/transmit area split rho (A_r = 0.08 rho/(1+rho)) [-]
uint32 valid_from_cpi       # first CPI this design applies to
bool held                   # true: the replan for valid_from_cpi missed optimizer.replan_deadline_s, so this
                            # is the design in force, re-sent for that CPI (docs/ros.md, replan deadline)
ComplexArray w              # DL beamformer W, shape [N_tx, K_dl], [sqrt(W)]
float64[] tx_trajectory_m   # [m] transmit positions, L x N_tx x 3 row-major
float64[] rx_trajectory_m   # [m] receive positions, L x N_rx x 3 row-major
uint32 n_pulses             # pulses per CPI, L
uint32 n_tx                 # transmit antennas N_tx
uint32 n_rx                 # receive antennas N_rx
ComplexArray code           # probing code c[l], shape [L]
string metrics_json         # JSON object of every surrogate metric computed on the design
bool feasible               # true if constraints (1a)-(1e) and the hard constraints hold
string[] violations         # human-readable list of violated constraints (empty if feasible)
string config_sha256        # sha256 of the scenario config the design was made for
uint32 seed                 # seed used to make the design
