"""Making the artefacts: the FMUs of a design (pythonfmu and native C twins), their SSPs, ``qlqg build``.

One floor of the house (see :mod:`cosim` for the whole map): above the engine
(:mod:`cosim`: it writes the SSPs with :mod:`cosim.ssp` and compiles with
:mod:`cosim.zig_cc`), below the studies and the report, which run and label
what it builds.

* :mod:`artefacts.pipeline`: :func:`build_all`, every artefact of a design, replaced together;
* :mod:`artefacts.build`: the pythonfmu FMUs (Plant, Controller, ControllerLQG) and what they carry;
* :mod:`artefacts.pid_build`: the PID baseline's FMU, its native twin and its SSPs (one call of the pipeline);
* :mod:`artefacts.native`: their native twins (C99, no Python at run time), cross-compiled by zig;
* :mod:`artefacts.names`: the names of the built files (each compensator's FMU and SSP, the plant's).
"""
from artefacts.pipeline import ARTEFACTS, BuildError, build_all

__all__ = ["ARTEFACTS", "BuildError", "build_all"]
