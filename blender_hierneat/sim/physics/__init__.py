"""Physics: MJCF, the network's I/O layout, tasks and fitness, lock-stepped episodes, the PD-alone check."""
