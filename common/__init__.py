"""Neutral ground every stage shares: the actor file format, the cost formulas of an MLP and
the atomic write (common.atomic), the command-line error boundary (common.cli). Imports
nothing of the project."""
