"""Studies: the step map, cell maps, continuation, design, robustness, reports and sweeps."""
