"""Signal analysis (pure): periods, damped-oscillation fits, swing extremes."""
