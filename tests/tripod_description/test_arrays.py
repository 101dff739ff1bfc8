"""tripod_common.shapes: the one shape check of the array inputs."""
import numpy as np
import pytest

from tripod_common.shapes import as_shape

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def test_a_float64_contiguous_array_of_the_shape_passes_uncopied():
    a = np.arange(18.0)
    assert as_shape("q", a, (18,)) is a  # the hot path pays no copy


def test_other_inputs_come_back_as_contiguous_float64():
    strided = np.arange(36.0)[::2]  # a view the compiled kernels cannot take as it is
    out = as_shape("q", strided, (18,))
    assert out.flags.c_contiguous and out.dtype == np.float64
    np.testing.assert_array_equal(out, strided)
    np.testing.assert_array_equal(as_shape("tau", [1, 2, 3], (3,)), [1.0, 2.0, 3.0])


@pytest.mark.parametrize("given, shape", [(np.zeros(17), (17,)), (np.zeros((18, 1)), (18, 1)),
                                          (np.zeros((3, 3)), (3, 3))])
def test_a_wrong_shape_is_refused_naming_the_input_the_shape_expected_and_given(given, shape):
    expected = (18,) if shape != (3, 3) else (4, 4)
    with pytest.raises(ValueError, match=rf"^qdd_star: expected shape \({expected[0]},"
                                         rf".*got \({shape[0]},"):
        as_shape("qdd_star", given, expected)
