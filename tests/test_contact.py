"""Contact half-length from the paper's Table 1 (docs/model.md 2.10)."""

import numpy as np
import pytest

from tiremu.estimator.contact import contact_half_length, contact_half_width


@pytest.mark.parametrize(
    ("p", "new", "worn"), [(2.0, 60.0, 55.0), (2.4, 55.5, 49.5), (2.8, 52.0, 45.0)]
)
def test_table_1_values(p, new, worn):
    assert float(contact_half_length(p, "new")) == pytest.approx(new / 1000)
    assert float(contact_half_length(p, "worn")) == pytest.approx(worn / 1000)
    assert float(contact_half_length(p, 7.0)) == pytest.approx(new / 1000)
    assert float(contact_half_length(p, 2.0)) == pytest.approx(worn / 1000)


def test_interpolation_in_pressure_and_tread_depth():
    assert float(contact_half_length(2.2, "new")) == pytest.approx((0.060 + 0.0555) / 2)
    assert float(contact_half_length(2.4, 4.5)) == pytest.approx((0.0555 + 0.0495) / 2)
    a = contact_half_length(np.array([2.0, 2.6]), "worn")
    np.testing.assert_allclose(a, [0.055, (0.0495 + 0.045) / 2])


def test_width():
    assert float(contact_half_width(2.4, "new")) == pytest.approx(0.078)


def test_outside_table_is_an_error_unless_asked():
    with pytest.raises(ValueError, match=r"outside Table 1's 2.0-2.8 bar"):
        contact_half_length(3.0)
    with pytest.raises(ValueError, match="tread depth"):
        contact_half_length(2.4, 9.0)
    with pytest.raises(ValueError, match="wear"):
        contact_half_length(2.4, "bald")
    extrapolated = float(contact_half_length(3.2, "new", extrapolate=True))
    assert extrapolated == pytest.approx(0.052 - (0.0555 - 0.052))
