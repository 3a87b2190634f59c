"""Run folders (config, signals, events, summary, plots): written by dry and live runs, read by replay and
compare. Imports model/ and analysis/ only (the controller writes through the RunLog protocol)."""
