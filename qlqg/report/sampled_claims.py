"""Section 2's verdicts on the paper's step claims, as the judge of section 8's sampled loop.

Section 8 judges the sampled loop by the claims and the criteria of section 2, not by a second
version of them: by section 2's own rows, computed on one compensator's runs and read back. The
rows are those :func:`qlqg.report.markdown.render_report` writes for the design: the paper's table
(``qlqg.report.markdown._claims_lines``) for the paper's design, :func:`qlqg.report.plant.claims_lines`
for any other. A claim of compensator ``kind`` is a row ``| QLQG/LTR: <claim> | measured |
tolerance | verdict |``; a verdict that reads "yes..." holds, "**no**..." does not, anything else
is not judged (the row says why). The rows about both compensators at once ("QLQG/LTR keeps the
performance where LQG/LTR loses it") or about the design (specs 2-4) speak of no single
compensator's step runs and are not among them.

:class:`Section2Claims` is what :func:`qlqg.studies.sampled.sampled_study` is given as its ``judge``
(the study's floor does not import the report's).
"""
from __future__ import annotations

from qlqg.report.claims import never_moves
from qlqg.report.format import compensator_label

__all__ = ["Section2Claims", "row_verdict"]


def row_verdict(line):
    """``(claim, holds, why)`` of one row of section 2's claims table: the claim (first cell),
    True / False / None (not judged) from the verdict (last cell), and the verdict in words."""
    cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
    claim, verdict = cells[0], cells[-1]
    holds = True if verdict.startswith("yes") else False if verdict.startswith("**no**") else None
    return claim, holds, verdict.replace("**", "")


class Section2Claims:
    """The verdicts of section 2 on one compensator's step runs: ``judge(kind, runs) -> {claim: (holds, why)}``.

    Parameters
    ----------
    rows : callable
        ``rows(experiments) -> lines``: section 2's claims table (Markdown lines) of the runs
        (:class:`qlqg.studies.experiments.Experiment` or any object with ``controller``,
        ``amplitude_deg``, ``time``, ``r``, ``y`` and ``metrics``).
    """

    def __init__(self, rows):
        self._rows = rows

    @classmethod
    def of_design(cls, d):
        """Section 2's table for the design ``d`` (:class:`design.Design`), as the report chooses it."""
        from qlqg.report.plant import claims_lines, is_paper_design

        if is_paper_design(d):
            from qlqg.report.markdown import _claims_lines

            # the dead band (``d``) only adds words beside the verdicts; its lines need both compensators
            return cls(lambda runs: _claims_lines(runs))
        return cls(lambda runs: claims_lines(d, runs))

    def __call__(self, kind, runs):
        """``{claim: (holds, why)}`` for the claims of ``kind`` ("qlqg" or "lqg"), in section 2's order,
        the claim without its compensator's name ("no overshoot for any input")."""
        head = f"{compensator_label(kind)}: "
        out = {}
        for line in self._rows(list(runs)):
            if not line.startswith("| "):
                continue
            claim, holds, why = row_verdict(line)
            if claim.startswith(head):
                out[claim[len(head):]] = (holds, why)
        return out

    @staticmethod
    def stuck(run):
        """The run's load never moves (:func:`qlqg.report.claims.never_moves`): it has no settling time."""
        return never_moves(run)
