"""covermarl.training: the training loops, collector, checkpoints and metrics logger."""
