"""``qlqg bench``: the project's speed bars, each measured as the minimum of repeats, never asserted.

* :mod:`qlqg.bench.command`: the subcommand, the runner and its table;
* :mod:`qlqg.bench.registry`: :func:`~qlqg.bench.registry.register`, used by every measurement module;
* :mod:`qlqg.bench.bench_design`, :mod:`qlqg.bench.bench_fmu`, :mod:`qlqg.bench.bench_cosim`,
  :mod:`qlqg.bench.bench_native`, :mod:`qlqg.bench.bench_fmi3`, :mod:`qlqg.bench.bench_sweep`, :mod:`qlqg.bench.bench_run`: the measurements;
* ``gain_slave.py``: the yardstick FMU's slave (y = k*u).
"""
