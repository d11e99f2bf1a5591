"""Training: the losses, one run's state and step, the loop over steps, checkpoints, and the
held-out evaluation."""
