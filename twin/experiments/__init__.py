"""Experiments run on the twin: the free-rocking period (paper Fig. 5)."""
