"""Studies over many runs: the operational envelope, seed sweeps and the sweep runner."""
