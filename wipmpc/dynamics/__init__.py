"""Robot dynamics: the reduced model (eqs. 1-3) and its feedback linearization (eqs. 4-6)."""
