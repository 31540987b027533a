"""covermarl.exploration."""
