"""Co-simulation master on fmpy (see docs/architecture.md).

Public API
----------
``cosim.system.System``            declare a system in Python (FMUs, start values, connections,
                                   controller port mapping, recording); ``.check()`` reports every
                                   definition error before anything runs
``cosim.system_toml.load_system``  read a system TOML file (format: ``docs/systems.md``);
                                   ``dump_system`` writes one
``cosim.builtin.builtin_system``   the built-in robots ``flexlink2dof`` and ``flexlink1dof``
``cosim.master.Master``            load once, ``run(port, duration, out_dir)`` any number of times
                                   (Gauss-Seidel or Jacobi, fixed step, fmpy low-level calls)
``cosim.port``                     the controller port interface (``ControllerPort``) and
                                   ``LawPort`` / ``OpenLoopPort`` / ``PDPort``
``cosim.recording``                ``RunResult`` (time series + metadata), ``load_run``
``cosim.plots.plot_run``           PNG plots of a run
``cosim.scenario``                 the default scenario of ``flexlink run`` (paper 1 Fig. 9)
``cosim.ssp``                      ``load_ssp`` / ``export_ssp`` (SSP 1.0 ``.ssp`` / ``.ssd``)
``cosim.container``                ``export_container``: the whole robot as one container FMU
``cosim.errors``                   ``CosimError`` and its subclasses
"""
