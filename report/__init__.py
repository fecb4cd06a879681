"""The report and every figure: ``report.md`` beside the paper, the paper's Fig. 5-13, the sweep's and the validation's figures.

One floor of the house (see :mod:`cosim` for the whole map): above the
artefacts and the engine; beside :mod:`studies`, which it never imports (it
renders the plain data a study returns).

* :mod:`report.markdown`: :func:`~report.markdown.write_report`, the whole report;
* :mod:`report.plant`: the sections for a servo other than the paper's;
* :mod:`report.claims`: the verdicts on the paper's claims, each a function of its runs (diverged,
  stuck, at rest; the dead band, overshoot, speed);
* :mod:`report.method`: section 6, the method's side studies;
* :mod:`report.sampled`: section 8, the sampled-data loop; :mod:`report.sampled_claims`: section 2's
  verdicts as the judge of that study;
* :mod:`report.format`: numbers, vectors, marks, the spec bounds in words;
* :mod:`report.figures`: the paper's figures; :mod:`report.sweep_figures`,
  :mod:`report.trace_figures`, :mod:`report.validation_figures`: the studies' figures.
"""
