"""covermarl.algos."""
