"""covermarl.buffers."""
