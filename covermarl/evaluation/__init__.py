"""covermarl.evaluation: held-out evaluation, episode metrics, confidence intervals, seeds."""
