"""Studies over many designs or a whole bag: the paper's figures (`reproduce`, and over seeds:
`over_seeds`), parameter sweeps (`sweep`) and where their tasks run (`executor`), the BS receivers
compared (`aware_receiver`), every detector on one bag (`league`)."""
