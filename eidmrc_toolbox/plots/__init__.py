"""Plots: frequency responses, loop shaping and time responses (matplotlib / python-control)."""
