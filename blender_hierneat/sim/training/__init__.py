"""Training: the trainer, job events, the Ray backend, plots."""
