"""The tuner's bar over the servo box, servos 0-5 of the corpus (tests/tune_corpus.py)."""
import pytest

from tune_corpus import check_servo


@pytest.mark.parametrize("i", range(0, 6))
def test_the_tuned_design_meets_the_bar_on_its_native_loop(i, tmp_path):
    check_servo(i, tmp_path)
