"""coop_marl."""
