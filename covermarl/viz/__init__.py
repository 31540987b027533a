"""covermarl.viz."""
