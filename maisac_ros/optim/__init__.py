"""The stage-wise alternating optimisation of the paper's §IV (MWS -> HC -> EDD -> BCP) and the benchmarks B1-B3."""
