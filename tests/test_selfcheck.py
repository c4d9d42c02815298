import numpy as np
import pytest

from umirobot_edu.course.selfcheck import check


def test_not_attempted_is_not_a_failure(capsys):
    assert check("fk", None, [1, 2, 3]) is False
    assert "not attempted" in capsys.readouterr().out


def test_correct_and_wrong_answers():
    assert check("x", [1.0, 2.0], np.array([1.0, 2.0]))
    with pytest.raises(AssertionError, match="expected shape"):
        check("x", [1.0], [1.0, 2.0])
    with pytest.raises(AssertionError, match="largest difference"):
        check("x", [1.0, 2.5], [1.0, 2.0])
    with pytest.raises(AssertionError, match="NaN"):
        check("x", [np.nan], [1.0])
    assert check("r", [-1, 0, 0, 0], [1, 0, 0, 0], up_to_sign=True)
