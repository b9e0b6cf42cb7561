# A heartbeat of a long computation: what a node is busy with while it lasts (one beat every
# ~0.5 s; none for work shorter than that). `maisac launch`'s stall watch and bs_tx's waits count a
# node whose beats show its computing thread's CPU time advancing as busy, not stalled
# (docs/ros.md, "Busy is not stalled").

std_msgs/Header header      # stamp = wall time of the beat
string run_id               # the run that published it (storage/runs.py); '' = an unbound node's
string node                 # fully-qualified name of the busy node
string activity             # what it computes, e.g. "replan of the design for CPI 4 (gradient)"
string detail               # its latest progress, e.g. "stage hc, AO iteration 2" ('' = none yet)
int32 cpi                   # the CPI the work is for; -1 = none
float64 elapsed_s           # [s] wall time since the activity began
float64 cpu_s               # [s] CPU time of the computing thread since the activity began
bool done                   # true on the last beat of an activity: it has ended
