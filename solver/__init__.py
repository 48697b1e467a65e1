"""Riemann-SPH solver core: pure numerics behind a narrow sink interface."""

__version__ = "0.1.0"
