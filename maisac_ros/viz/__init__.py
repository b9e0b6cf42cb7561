"""Pictures: static matplotlib figures (`figures`, `curves`) and rerun recordings (`rerun`)."""
