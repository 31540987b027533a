"""covermarl.models."""
