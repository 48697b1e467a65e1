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

#: fluid-wall models (fixed boundary particles, Riemann flux with the mirrored state)
#: "riemann-muscl": the wall-normal velocity jump reconstructed at the wall plane;
#: "riemann-first-order": the particle's own normal velocity (the impedance rho c0 u.n acts
#: on every wall-normal motion, and damps waves);
#: "riemann-lowdiss": the particle's own normal velocity, its jump in P_E limited as in
#: "acoustic-lowdiss" (Zhang, Hu & Adams 2017) with the factor 30 instead of 3
#: (physics.WALL_LOWDISS_K): the impedance acts on impacts, not on waves
WALL_MODELS = {"riemann-muscl": 0, "riemann-first-order": 1, "riemann-lowdiss": 2}

#: particle shifting after each step: "none", or "delta-plus": the shifting of Sun et al. (2017)
#: delta+-SPH, tangential only at the free surface (physics.shifting)
SHIFTING = {"none": 0, "delta-plus": 1}

#: the MUSCL reconstruction of the pressure at a fluid pair: "none", or "hydrostatic": the pair's
#: hydrostatic jump rho f.d (f the body force per unit mass, gravity and the imposed motion's
#: fictitious forces without Coriolis) is taken out before the slope limiter and put back after
#: it, so the limiter acts on the dynamic pressure only and a clipped slope does not diffuse the
#: hydrostatic part through the Riemann solver (a well-balanced reconstruction; issue 34)
BALANCE = {"none": 0, "hydrostatic": 1}

#: scheme defaults per number of dimensions (a case field that is not given takes these),
#: chosen from the standing-wave, dam-break and Martin & Moyce measurements of issue 13 (the
#: README's Validation section): the "riemann-lowdiss" wall in both, h/dr 2.0 in 2D (the first
#: mode within 0.2-0.5 % at H/dr 20-80; at 1.5 it runs 1.6 % fast) and 1.5 in 3D (-1.1 % over
#: 10 periods at H/dr 12, the best measured there: h/dr 2.0 spreads the kernel over a third of
#: the depth and runs 2.3 % slow, the first-order wall at 1.5 keeps 0.14 of the mode). No
#: shifting in either, and close-pair collisions at 0.4 dr in 2D (issue 34): the 2D storm under
#: "delta-plus" shifting spreads its field at unchanged volumes (its level +10.8 % after 20 s) and
#: pairs, and stops at 36 s; without shifting it pairs from 1 s and collapses at 67 s; with the
#: collisions it runs 1,000,435 steps (440 s) with at most 0.42 % of its particles within 0.3 dr
#: and sum m/rho within 0.025 %, though its field still spreads, ten times slower (settled level
#: +10.7 % of H after 440 s, +96 % under "delta-plus"; docs/validation/long/storm-2d-unbalanced/). What
#: "delta-plus" was chosen for, re-measured side by side in the README (Wave fidelity): from a
#: disordered start it keeps twice the standing wave; 20 % more CPU per step against 4 %. The
#: hydrostatic balance in 2D (issue 34): without it the storm's volumes lose their hydrostatic
#: stratification where the limiter clips (its settled level +3.0 % of H after 93.5 s; with it
#: +0.5 %), and the wave from a disordered field keeps 0.753 instead of 0.699 at H/dr 40. Not yet
#: in 3D: there it takes the first mode at H/dr 12 to -0.97 % from -1.09 % over 10 periods (0.631
#: kept instead of 0.589), but a 3D run compiled afresh and the same run from numba's cache end
#: in other round-off (tests/solver/test_restart.py::test_cold_numba_cache_gives_the_same_run):
#: near still water the limiter meets the dynamic pressure's round-off, and the two builds
#: evaluate it differently; a resumed 3D run would not continue bit for bit. The volume
#: consistency in 2D (issue 34; 600 h/c0, targets by lambda): the storm's field no longer spreads
#: (its first 93.5 s settled: level +0.11 % of H against +2.1 %; the Voronoi cells within +1.0 % over
#: 217 s against +5.1 %) and the wave from a disordered field keeps 0.834 at H/dr 40; 15 % more CPU
#: in the storm. Collisions that part a pair inside 0.4 dr over 10 h/c0 (2D): where two free
#: surfaces meet (the storm at 208 s) a stopped pair is pushed on to 0.2 dr by the water behind, and
#: 1.7 % of the particles sat within 0.3 dr for 0.3 s; parted, none comes within 0.35 dr there.
#: The consistency in 3D too: lng-dw at H/dr 16 over 100,163 steps settles with its level +0.35 %
#: of H above the still water of its volume (without: +7.2 %) and its cells at +0.7 % (+4.8 %);
#: the 3D wave at H/dr 12 keeps 0.569 instead of 0.589, its period -1.07 % instead of -1.09 %.
SCHEME_DEFAULTS = {
    2: {"h_over_dr": 2.0, "riemann": "acoustic", "wall": "riemann-lowdiss", "shifting": "none", "collisions": 0.4,
        "collisions_part": 10.0, "balance": "hydrostatic", "consistency": 600.0},
    3: {"h_over_dr": 1.5, "riemann": "acoustic", "wall": "riemann-lowdiss", "shifting": "none", "collisions": 0.0,
        "collisions_part": 0.0, "balance": "none", "consistency": 600.0},
}
