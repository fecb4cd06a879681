"""The report and every figure: ``report.md`` beside the paper, the paper's Fig. 5-13, the sweep's and the validation's figures.

One floor of the house (see :mod:`qlqg` for the whole map): above the
artefacts and the engine; beside :mod:`qlqg.studies`, which it never imports (it
renders the plain data a study returns).

* :mod:`qlqg.report.markdown`: :func:`~qlqg.report.markdown.write_report`, the whole report;
* :mod:`qlqg.report.plant`: the sections for a servo other than the paper's;
* :mod:`qlqg.report.claims`: the verdicts on the paper's claims, each a function of its runs (diverged,
  stuck, at rest; the dead band, overshoot, speed);
* :mod:`qlqg.report.method`: section 6, the method's side studies;
* :mod:`qlqg.report.sampled`: section 8, the sampled-data loop; :mod:`qlqg.report.sampled_claims`: section 2's
  verdicts as the judge of that study;
* :mod:`qlqg.report.format`: numbers, vectors, marks, the spec bounds in words;
* :mod:`qlqg.report.figures`: the paper's figures; :mod:`qlqg.report.sweep_figures`,
  :mod:`qlqg.report.trace_figures`, :mod:`qlqg.report.validation_figures`: the studies' figures.
"""
