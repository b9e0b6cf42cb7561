# A consumer's account of one CPI. Consumers publish it when they finish CPI k so that a
# lockstep driver can wait for "all consumers finished CPI k" before sending CPI k+1.

std_msgs/Header header              # stamp = simulated end time of the CPI
string run_id                       # the run that published it (storage/runs.py); '' = an unbound node's
uint32 cpi                          # coherent processing interval index, 0-based
string node                         # fully-qualified name of the reporting node
uint32 pulses_expected              # pulses per CPI, L
uint32 pulses_received              # valid pulses accepted for this CPI
uint32 pulses_dropped_malformed     # messages rejected by validation (shape, non-finite values)
uint32 pulses_out_of_order          # messages that arrived for a CPI already closed or out of order
uint32 foreign_messages             # messages of other runs this node dropped so far (cumulative)
bool complete                       # true if pulses_received == pulses_expected
bool design_held                    # the CPI went out with the design in force: its replan missed
                                    # optimizer.replan_deadline_s (from the CPI's ProbingReference / DlReference)
