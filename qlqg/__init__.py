"""The command line ``qlqg``, the whole run (``qlqg run``) and the benchmarks: the top floor of the house.

See :mod:`cosim` for the whole map. Every other package lies below this one;
it is the only one that ties the studies to the report.

* :mod:`qlqg.cli`: ``main``, the parser and the registry of subcommands;
* :mod:`qlqg.errors`: :class:`~qlqg.errors.CommandError` and SIGTERM, shared by the subcommands;
* :mod:`qlqg.commands` (build, cosim, run), :mod:`qlqg.export`, :mod:`qlqg.ssp_cli`,
  :mod:`qlqg.sweep_cli`, :mod:`qlqg.validate_cli`: the subcommands; :mod:`qlqg.cosim_options`: their options;
* :mod:`qlqg.run`: :func:`~qlqg.run.run`, design to report with its outputs replaced together;
* :mod:`qlqg.bench`: ``qlqg bench``, the project's speed bars.
"""
