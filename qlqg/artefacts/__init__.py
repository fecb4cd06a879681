"""Making the artefacts: the FMUs of a design (pythonfmu and native C twins), their SSPs, ``qlqg build``.

One floor of the house (see :mod:`qlqg` for the whole map): above the engine
(:mod:`qlqg.cosim`: it writes the SSPs with :mod:`qlqg.cosim.ssp` and compiles with
:mod:`qlqg.cosim.zig_cc`), below the studies and the report, which run and label
what it builds.

* :mod:`qlqg.artefacts.pipeline`: :func:`build_all`, every artefact of a design, replaced together;
* :mod:`qlqg.artefacts.build`: the pythonfmu FMUs (Plant, Controller, ControllerLQG) and what they carry;
* :mod:`qlqg.artefacts.pid_build`: the PID baseline's FMU, its native twin and its SSPs (one call of the pipeline);
* :mod:`qlqg.artefacts.native`: their native twins (C99, no Python at run time), cross-compiled by zig;
* :mod:`qlqg.artefacts.names`: the names of the built files (each compensator's FMU and SSP, the plant's).
"""
from qlqg.artefacts.pipeline import ARTEFACTS, BuildError, build_all

__all__ = ["ARTEFACTS", "BuildError", "build_all"]
