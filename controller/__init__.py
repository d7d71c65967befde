"""Control design, analysis and real-time control laws for very lightweight flexible-link robots.

Sub-packages
------------
design
    Offline design from specifications: the inner-loop pole placement (paper 1 (7)-(8), paper 2
    (25)-(29)), the attitude-dependent term omega^2(phi20*) (paper 1 (43)-(45)), the outer-loop
    fractional and integer controllers of paper 1 (51)-(59), (65) and the D^alpha / PD force-control
    controllers of paper 2 (41)-(55), and the friction limit cycle of the inner loops with its
    dead-zone remedy (paper 1 Sec. VI-G, describing function).
fractional
    Integer-order realisations of s^alpha (Oustaloup, refined Oustaloup, least-squares fit as
    MATLAB ``invfreqs``), the real-time Grunwald-Letnikov operator (paper 2 (72)-(73)) and
    discretisation at the sampling period.
analysis
    Frequency analysis (margins choosing the crossover above the resonance, Bode and Nyquist data),
    sensitivity functions (paper 1 (60)-(62)), realisation error reports, the eigenvalues of Xi
    (paper 1 (24)) and the quadratic-stability region of the switching free/contact system
    (paper 2, Theorems 1-2).
laws, registry, law
    The real-time control laws and their selection by name; ``deployment`` (the checked discrete
    outer controller and the friction remedy a law deploys), ``params`` (``KEY=VALUE`` settings).

``controller`` never imports ``cosim`` or ``hil``: a control law sees measured signals and time only.
"""
