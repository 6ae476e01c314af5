"""Numerical studies on the model: path landscapes, optimal control, stability, tuning, figures."""
