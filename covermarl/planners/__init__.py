"""covermarl.planners."""
