"""Driving a Simulation step by step in tests."""

from __future__ import annotations

from collections.abc import Callable

from solver.case import Case
from solver.simulation import Simulation


def run_steps(case: Case, every: Callable[[Simulation], None] | None = None, until: float | None = None) -> Simulation:
    """Advance to ``until`` (default t_end) with diagnostics (and divergence checks) every step."""
    sim = Simulation(case)
    t_end = case.time.t_end if until is None else until
    umax = 0.0
    while sim.t < t_end - 1e-12:
        sim.advance(umax)
        umax = sim.diagnostics().max_mach * case.fluid.c0
        if every is not None:
            every(sim)
    return sim
