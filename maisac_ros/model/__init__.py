"""The physics of the paper's §II-§III: geometry, channels, per-pulse signals, DD maps, surrogates,
designs (numpy only)."""
