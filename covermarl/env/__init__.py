"""covermarl.env."""
