"""Offline controller design from specifications (paper 1 Sec. IV-VI, paper 2 Sec. 3-4).

Modules: `inner_loop` (pole placement of the motor PIDs), `attitude` (omega^2(phi20*), D_c0),
`outer` (paper 1's FOC (51) and comparators (57)-(59), (65)), `force` (paper 2's D^alpha (43) and
PD (42) controllers), `friction_cycle` (the friction limit cycle of the inner loops predicted by a
describing function, and the dead-zone remedy of paper 1 Sec. VI-G).
"""
