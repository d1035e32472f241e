"""Identification of the plants' model parameters from measured run data (SPEC 2.7, 3)."""
