"""Studies over many designs or a whole bag: the paper's figures (`reproduce`, and over seeds:
`over_seeds`), parameter sweeps (`sweep`) and where their tasks run (`executor`), any sweep as a
figure (`sweep_plot`), how far the deception holds in worlds that are not the model (`robustness`,
with `impairments`, `world_dl_sinr`, `seed_mean`, `breakpoints`), the BS receivers compared
(`aware_receiver`), every detector on one bag (`league`)."""
