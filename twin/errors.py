"""Typed errors every part of twin may raise (shared, like twin.config; imports nothing).

The `rockwalk` command (scripts/) maps them, and ValueError in general, to one line on stderr and exit 2:
- `MeasurementError`: an experiment or a calibration ran but its data cannot give the figure asked for (too few
  cycles, the object moved during a rest, ...). Its message says what to change.
"""
from __future__ import annotations


class MeasurementError(ValueError):
    """A measurement that cannot be made from the data recorded; the message says what to change."""


__all__ = ["MeasurementError"]
