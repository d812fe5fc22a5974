"""Neutral ground every stage shares: the actor file format, the cost formulas of an MLP and
the atomic write. Imports nothing of the project."""
