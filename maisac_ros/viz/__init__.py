"""Pictures: static matplotlib figures (`figures`) and rerun recordings (`rerun`)."""
