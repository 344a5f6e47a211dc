"""Figures (matplotlib, Agg backend): maps and overlays people would rather look at than read."""
