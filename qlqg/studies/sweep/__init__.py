"""Sweeps of co-simulations on Dask: amplitudes x controllers x Monte Carlo plants (``qlqg sweep``).

* :mod:`qlqg.studies.sweep.sweep`: :func:`~qlqg.studies.sweep.sweep.run_sweep` and the rest of the
  client side (the face of this room: it re-exports the names of the modules below);
* :mod:`qlqg.studies.sweep.cases`: the cases (amplitudes, controllers, plant samples, stable ids);
* :mod:`qlqg.studies.sweep.fmus`: the built FMUs, shipped as bytes, written once per worker;
* :mod:`qlqg.studies.sweep.case`: one case as a worker runs it (co-simulation, metrics, its row);
* :mod:`qlqg.studies.sweep.worker` and :mod:`qlqg.studies.sweep.case_runner`: the worker's case process;
* :mod:`qlqg.studies.sweep.engine`: the Dask cluster and the progress bar;
* :mod:`qlqg.studies.sweep.columns`: the result columns, the sweep's error, the file lock;
* :mod:`qlqg.studies.sweep.results`, :mod:`qlqg.studies.sweep.parquet`: the CSV and the Parquet results.
"""
