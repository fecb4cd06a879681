"""The tuner's bar over the servo box, servos 6-11 of the corpus (tests/tune_corpus.py)."""
import pytest

from tune_corpus import check_servo


@pytest.mark.parametrize("i", range(6, 12))
def test_the_tuned_design_meets_the_bar_on_its_native_loop(i, tmp_path):
    check_servo(i, tmp_path)
