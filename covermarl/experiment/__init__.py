"""covermarl.experiment."""
