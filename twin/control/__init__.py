"""The rock-and-walk controller: uses model/, estimation/ and robot/ only, never a backend."""
