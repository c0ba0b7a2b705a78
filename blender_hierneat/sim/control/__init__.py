"""Control: the controller file, playback, trajectories."""
