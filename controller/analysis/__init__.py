"""Offline analysis of the designed controllers (computation only; plotting lives in `plots`).

Modules: `frequency` (margins above the resonance, Bode/Nyquist data), `sensitivity` ((60)-(62)),
`stability` (Xi (24), linear eps bound), `switching` (paper 2 quadratic stability, Theorems 1-2),
`realisation_report` (Sec. VI-H error reports, discretisation checks), `plots` (matplotlib, Agg).
"""
