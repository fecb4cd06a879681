"""The studies: what is run on the built artefacts and measured.

One floor of the house (see :mod:`qlqg` for the whole map): above the
artefacts and the engine; beside :mod:`qlqg.report`, which it never imports (the
command line hands a study's data to the report, or a drawing function to the
study).

* :mod:`qlqg.studies.experiments`: the paper's six step experiments (Fig. 8, 13);
* :mod:`qlqg.studies.montecarlo`: white-noise runs of the FMUs against the prediction of Eq. (35);
* :mod:`qlqg.studies.validation`: ``qlqg validate``, the Monte Carlo validation on Dask, and the Psi table;
  :mod:`qlqg.studies.validation_runs`: its runs' store (``runs.jsonl``), Dask task and execution;
* :mod:`qlqg.studies.rho_trade`: recovery against control effort over rho;
* :mod:`qlqg.studies.method`: the side studies of ``qlqg run`` (Psi, short Monte Carlo, rho trade);
* :mod:`qlqg.studies.sweep`: sweeps of amplitudes x controllers x plants on Dask;
* :mod:`qlqg.studies.hunting`: the servo loop with any piecewise-affine compensator run long with exact
  stick-slip, and the limit cycle (hunting) measured, the check of :mod:`design.limit_cycle`.
"""
