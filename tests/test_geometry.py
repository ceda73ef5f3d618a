"""The one minimum-image rule (jamstress.geometry): (−L/2, L/2], ties at +L/2, scalar and array forms equal bit for bit."""

import numpy as np

from jamstress import geometry
from jamstress.stress import minimum_image as stress_minimum_image


def test_ties_go_to_plus_half_box_in_both_forms():
    box = (10.0, 4.0)
    d = np.array([[5.0, -2.0], [-5.0, 2.0], [15.0, -6.0], [-25.0, 6.0]])
    want = np.array([[5.0, 2.0], [5.0, 2.0], [5.0, 2.0], [5.0, 2.0]])
    assert np.array_equal(geometry.minimum_image(d, box), want)
    for row in d[:2]:
        assert [geometry.min_image(row[0], box[0]), geometry.min_image(row[1], box[1])] == [5.0, 2.0]


def test_scalar_and_array_forms_give_the_same_bits_on_wrapped_differences():
    """Differences of coordinates in [0, L), including exact ties and the values next to them."""
    rng = np.random.default_rng(3)
    L = 7.3
    x = rng.uniform(0.0, L, size=(2, 4000))
    d = np.concatenate([x[0] - x[1], [0.5 * L, -0.5 * L, np.nextafter(0.5 * L, 0), np.nextafter(0.5 * L, L),
                                      np.nextafter(-0.5 * L, 0), np.nextafter(-0.5 * L, -L), 0.0, -0.0]])
    scalar = np.array([geometry.min_image(v, L) for v in d])
    array = geometry.minimum_image(np.stack([d, d], axis=1), (L, L))
    assert np.array_equal(scalar.view(np.int64), array[:, 0].view(np.int64))
    assert np.all((array > -0.5 * L) & (array <= 0.5 * L))
    # the image is d shifted by a whole number of boxes
    assert np.allclose((d - scalar) / L, np.round((d - scalar) / L), rtol=0, atol=1e-12)


def test_array_form_reduces_any_number_of_boxes_exactly():
    """Unwrapped differences (many boxes away) land where their offset within a box says, exactly."""
    L = 2.5
    offsets = np.array([0.375, -1.125, 1.25, -1.25, 0.0])  # dyadic: every d below is exact
    turns = np.array([-40.0, -3.0, 1.0, 2.0, 17.0])
    d = offsets[:, None] + L * turns[None, :]
    out = geometry.minimum_image(np.stack([d.ravel(), d.ravel()], axis=1), (L, L))[:, 0].reshape(d.shape)
    want = np.array([0.375, -1.125, 1.25, 1.25, 0.0])
    assert np.array_equal(out, np.broadcast_to(want[:, None], out.shape))


def test_stress_reexports_the_same_function():
    assert stress_minimum_image is geometry.minimum_image
