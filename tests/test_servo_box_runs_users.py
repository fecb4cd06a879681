"""``qlqg run --plant`` is honest for the users' servos of issue 27 (a precision stage, a robot joint, the joint with integral action): exit 0, every side study, nothing diverged,
no absurd number (the check: :func:`servo_box_runs.check_run_is_honest`)."""
import pytest

from servo_box_runs import ISSUE_SERVOS, RUN_CORPUS, check_run_is_honest  # noqa: F401


@pytest.mark.parametrize("name", list(ISSUE_SERVOS))
def test_qlqg_run_is_honest_for_servos_of_the_box(name, tmp_path, capsys):
    check_run_is_honest(name, tmp_path, capsys)
