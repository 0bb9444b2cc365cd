"""The argument-checking layer: real finite numbers only, condition-aware rank tests.

Expected values come from closed forms (the pseudo-inverse of ``c I`` is ``I / c``,
the condition number of ``[[1, 1], [1, 1 + d]]`` is ``4 / d + O(1)``) and from
numpy's own ``pinv`` as a second method.
"""

import datetime

import numpy as np
import pytest

from eidmrc_toolbox import DimensionError, InputError
from eidmrc_toolbox._validation import (
    MAX_CONDITION,
    as_matrix,
    as_positive_scalar,
    as_real_array,
    as_real_scalar,
    as_vector,
    check_full_rank,
    check_hurwitz,
    condition_number,
    left_pseudo_inverse,
)


def _deep(depth):
    out = 1.0
    for _ in range(depth):
        out = [out]
    return out


@pytest.mark.parametrize(
    "value, fragment",
    [
        (None, "None"),
        (True, "bool"),
        ([True, False], "bool"),
        ([True, 2.0], "bool"),  # numpy alone would turn this into [1.0, 2.0]
        ("1.5", "string"),
        (["1.5", "2"], "string"),
        (np.array(["1"]), "string"),
        (b"1", "string"),
        (1 + 0.5j, "complex"),
        ([[1.0, 0.5j]], "complex"),
        (np.array([1 + 0j]), "complex"),  # even a zero imaginary part: refused, not dropped
        (np.datetime64("2020-01-01"), "datetime64"),
        (np.array(["2020-01-01"], dtype="datetime64[D]"), "datetime64"),
        (datetime.date(2020, 1, 1), "date"),
        (np.ma.array([1.0, 2.0], mask=[0, 1]), "masked"),
        ([object()], "object"),
        ([1.0, None], "None"),
        ({"a": 1.0}, "dict"),
        ([[10**400]], "too large"),
        (10**400, "too large"),
        ([[1.0], [1.0, 2.0]], "ragged"),
        (_deep(5000), "nested too deeply"),
        ([np.nan], "finite"),
        (np.array([1.0, np.inf]), "finite"),
        (1e308 * 10, "finite"),
    ],
)
def test_refused_values_name_the_argument(value, fragment):
    with pytest.raises(InputError, match=fragment) as info:
        as_real_array("A", value)
    assert info.value.argument == "A"
    assert str(info.value).startswith("A ")


def test_real_numbers_of_every_numpy_kind_are_accepted():
    for value in ([[1, 2], [3, 4]], np.arange(4, dtype=np.uint8), np.float32(2.5), 3):
        out = as_real_array("A", value)
        assert out.dtype == float
        np.testing.assert_array_equal(out, np.asarray(value, dtype=float))


def test_scalars():
    assert as_real_scalar("s", np.float32(2.0)) == 2.0
    assert as_real_scalar("s", np.array(4.0)) == 4.0
    assert as_real_scalar("s", -np.inf, allow_inf=True) == -np.inf
    for bad in ("2", True, None, 1j, [1.0, 2.0], np.nan):
        with pytest.raises(InputError) as info:
            as_positive_scalar("period", bad)
        assert info.value.argument == "period"
    with pytest.raises(InputError, match="finite"):
        as_real_scalar("s", np.inf)
    with pytest.raises(InputError, match="positive"):
        as_positive_scalar("dt", 0.0)
    assert as_positive_scalar("dt", 0, allow_zero=True) == 0.0


def test_matrix_and_vector_shapes():
    with pytest.raises(DimensionError, match="2-D"):
        as_matrix("A", np.zeros((2, 2, 2)))
    with pytest.raises(DimensionError, match="square"):
        as_matrix("A", np.zeros((2, 3)), square=True)
    with pytest.raises(DimensionError, match="entries"):
        as_vector("x0", [1.0, 2.0], size=3)
    assert not as_matrix("A", [[1.0]]).flags.writeable


def test_pseudo_inverse_matches_closed_form_and_numpy():
    rng = np.random.default_rng(11)
    M = rng.standard_normal((5, 3)) @ np.diag([1e3, 1.0, 1e-3])  # cond ~1e6: accepted
    np.testing.assert_allclose(left_pseudo_inverse("B1", M), np.linalg.pinv(M), rtol=1e-9)
    np.testing.assert_allclose(left_pseudo_inverse("B1", M) @ M, np.eye(3), atol=1e-9)
    # B1 = 1e160 I: B1' B1 overflows to inf, the SVD does not.
    np.testing.assert_array_equal(left_pseudo_inverse("B1", 1e160 * np.eye(2)), 1e-160 * np.eye(2))


def test_nearly_rank_deficient_matrix_refused_with_its_condition_number():
    d = 1e-8
    B1 = np.array([[1.0, 1.0], [1.0, 1.0 + d]])
    assert condition_number(B1) == pytest.approx(4.0 / d, rel=1e-6)
    with pytest.raises(InputError, match=r"condition number 4e\+08") as info:
        left_pseudo_inverse("B1", B1)
    assert info.value.argument == "B1"
    with pytest.raises(InputError, match="row rank"):
        check_full_rank("C", B1, "row")
    with pytest.raises(InputError, match="shape"):
        check_full_rank("B1", np.ones((1, 2)), "column")
    assert MAX_CONDITION == pytest.approx(1 / np.sqrt(np.finfo(float).eps))


def test_marginal_eigenvalues_count_as_unstable():
    singular = np.array([[0.5, 0.5], [0.5, 0.5]])  # eigenvalues 0 and 1 (computed: ~1e-17)
    with pytest.raises(InputError, match="marginal"):
        check_hurwitz("cutoff", singular, sign=+1, what="low-pass")
    near = np.array([[-1.0, 1.0], [1.0, -1.0 - 1e-12]])  # eigenvalues -5e-13, -2
    with pytest.raises(InputError, match="Ae"):
        check_hurwitz("Ae", near, what="stable filter")
    eig = check_hurwitz("Ae", np.diag([-101.0, -51.0]), what="stable filter")
    np.testing.assert_array_equal(np.sort(eig.real), [-101.0, -51.0])
