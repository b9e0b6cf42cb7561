"""Pictures: static matplotlib figures (`figures`, `curves`), rerun recordings (`rerun`) and the
Foxglove live view's channels and layout (`foxglove`)."""
