"""Studies over many designs or a whole bag: the paper's figures (`reproduce`), the detector league."""
