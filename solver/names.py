"""Names of the swappable numerical parts and the integer codes the kernels branch on.

Names are resolved here, outside the jitted code, so that every kernel is compiled once
and cached (a closure built per process would recompile every time).
"""

#: smoothing kernels, all with support radius 2h
KERNELS = {"wendland-c2": 0, "cubic-spline": 1}

#: interface (Riemann) solvers at the pair midpoint
#: "acoustic": linearized solver of the spec; "acoustic-lowdiss": the same with the
#: velocity jump in P_E limited as in Zhang, Hu & Adams (2017); "centered": the
#: dissipation-free variant (P_E, U_E = arithmetic means).
RIEMANN_SOLVERS = {"acoustic": 0, "acoustic-lowdiss": 1, "centered": 2}

#: MUSCL slope limiters; "first-order" disables the reconstruction
LIMITERS = {"minmod": 0, "vanleer": 1, "vanalbada": 2, "first-order": 3}
