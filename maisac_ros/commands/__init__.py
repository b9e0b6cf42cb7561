"""The `maisac` command line (`main`), one module per group of sub-commands."""
