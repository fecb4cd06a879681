"""qlqg-servo's own namespace: the command line, the whole run, and every room but the card's three.

The house, from the top floor down (each room imports only from the rooms below it;
``tests/test_house.py`` checks this with import-linter, as ``pyproject.toml`` declares)::

    qlqg.cli ...    the command line and its subcommands, the whole run (qlqg.run), the benchmarks (qlqg.bench)
    qlqg.studies    experiments, Monte Carlo, validation, rho trade, side studies, sweeps
    qlqg.report     the report and every figure      (studies and report do not know each other)
    qlqg.artefacts  making the FMUs (pythonfmu and native C), their SSPs, build_all
    qlqg.cosim      the engine: the FMPy master, its C loop, SSP files, stability, the reference
    design          the QLQG/LTR method (no FMI)                      } the card's packages, at the
    controller_fmu, plant_fmu   the models, their slaves and C twins   } top of the repository
    qlqg.fmi        the FMI plumbing of every FMU (Python and C)

Own modules: :mod:`qlqg.cli` (``main``, the parser, the registry of subcommands),
:mod:`qlqg.errors` (``CommandError``, SIGTERM), the subcommands :mod:`qlqg.commands`
(build, cosim, run), :mod:`qlqg.export`, :mod:`qlqg.ssp_cli`, :mod:`qlqg.sweep_cli`,
:mod:`qlqg.validate_cli` and their options :mod:`qlqg.cosim_options`, :mod:`qlqg.run`
(design to report, its outputs replaced together) and :mod:`qlqg.bench`.

This file imports nothing: importing ``plant_fmu`` or ``qlqg.fmi`` runs it. The pythonfmu FMUs
ship ``qlqg/fmi/`` in ``resources/`` without it (a namespace portion, which an installed
``qlqg`` always wins over: see :func:`qlqg.artefacts.build.stage_fmi_runtime`).
"""
