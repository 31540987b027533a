"""covermarl.paper: the paper's Table 1 and its figures."""
