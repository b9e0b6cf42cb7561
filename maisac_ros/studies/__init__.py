"""Studies over many designs or a whole bag: the paper's figures (`reproduce`), sweeps on Dask (`sweep`),
how far the deception holds in worlds that are not the model (`robustness`), the detector league."""
