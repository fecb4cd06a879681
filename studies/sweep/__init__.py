"""Sweeps of co-simulations on Dask: amplitudes x controllers x Monte Carlo plants (``qlqg sweep``).

* :mod:`studies.sweep.sweep`: :func:`~studies.sweep.sweep.run_sweep` and the rest of the
  client side (the face of this room: it re-exports the names of the modules below);
* :mod:`studies.sweep.cases`: the cases (amplitudes, controllers, plant samples, stable ids);
* :mod:`studies.sweep.fmus`: the built FMUs, shipped as bytes, written once per worker;
* :mod:`studies.sweep.case`: one case as a worker runs it (co-simulation, metrics, its row);
* :mod:`studies.sweep.worker` and :mod:`studies.sweep.case_runner`: the worker's case process;
* :mod:`studies.sweep.engine`: the Dask cluster and the progress bar;
* :mod:`studies.sweep.columns`: the result columns, the sweep's error, the file lock;
* :mod:`studies.sweep.results`, :mod:`studies.sweep.parquet`: the CSV and the Parquet results.
"""
