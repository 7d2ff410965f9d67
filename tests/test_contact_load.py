"""Contact half-length under load and its relative uncertainty (estimator.contact_load)."""

import numpy as np
import pytest

from tiremu.estimator import EstimatorConfig, SensorNoise, brush_forces, estimate
from tiremu.estimator.contact import contact_half_length
from tiremu.estimator.contact_load import (
    LAWS,
    ContactLoadModel,
    contact_half_length_at_load,
    load_exponent,
    scale_to_load,
)

R0, KZ = 0.316, 2.2e5
MODELS = [
    ContactLoadModel(law="de-hoogh"),
    ContactLoadModel(law="chord"),
    ContactLoadModel(law="power", exponent=0.7),
    ContactLoadModel(law="fixed"),
]


@pytest.mark.parametrize("model", MODELS, ids=LAWS)
@pytest.mark.parametrize("p", [2.0, 2.4, 2.8])
@pytest.mark.parametrize("wear", ["new", "worn"])
def test_reproduces_table_1_at_the_reference_load(model, p, wear):
    got = contact_half_length_at_load(4000.0, p, wear, model)
    assert float(got.a) == pytest.approx(float(contact_half_length(p, wear)), rel=1e-14)


def test_chord_law_against_circle_geometry():
    """Half chord of a circle of radius r0 whose centre is r0 - delta above the road."""
    fz = np.array([1500.0, 3000.0, 6000.0, 9000.0])
    delta = fz / KZ
    chord = np.sqrt(R0**2 - (R0 - delta) ** 2)
    chord_ref = np.sqrt(R0**2 - (R0 - 4000.0 / KZ) ** 2)
    got = scale_to_load(0.0555, fz, ContactLoadModel(law="chord"))
    np.testing.assert_allclose(got.a, 0.0555 * chord / chord_ref, rtol=1e-12)


def test_de_hoogh_law_against_the_ftreadsim_formula():
    """a = 0.4 r0 (rho/r0 + 2.25 sqrt(rho/r0)) (ftreadsim.m; edyn row_half_length)."""

    def raw(fz):
        rho = fz / KZ
        return 0.4 * R0 * (rho / R0 + 2.25 * np.sqrt(rho / R0))

    fz = np.array([2000.0, 4000.0, 7000.0])
    got = scale_to_load(0.06, fz, ContactLoadModel())
    np.testing.assert_allclose(got.a, 0.06 * raw(fz) / raw(4000.0), rtol=1e-12)
    assert float(got.a[0]) == pytest.approx(0.06 * 0.5**0.55, rel=0.03)  # exponent ~0.55


def test_power_law():
    got = scale_to_load(0.05, [2000.0, 8000.0], ContactLoadModel(law="power", exponent=0.7))
    np.testing.assert_allclose(got.a, 0.05 * np.array([0.5, 2.0]) ** 0.7, rtol=1e-13)


@pytest.mark.parametrize("law", ["de-hoogh", "chord"])
def test_load_exponent_against_a_finite_difference(law):
    model = ContactLoadModel(law=law)
    for fz in (1500.0, 4000.0, 8000.0):
        h = 1e-5
        up = float(scale_to_load(1.0, fz * np.exp(h), model).a)
        down = float(scale_to_load(1.0, fz * np.exp(-h), model).a)
        numeric = (np.log(up) - np.log(down)) / (2 * h)
        assert float(load_exponent(fz, model)) == pytest.approx(numeric, rel=1e-7)
    assert 0.45 < float(load_exponent(4000.0, model)) < 0.6


def test_larger_load_longer_contact():
    fz = np.linspace(500.0, 10000.0, 50)
    for model in MODELS[:3]:
        assert np.all(np.diff(scale_to_load(0.055, fz, model).a) > 0)


def test_relative_uncertainty():
    model = ContactLoadModel(table_rel=0.004, reference_load_rel=0.05, slope_std=0.1)
    n_ref = float(load_exponent(4000.0, model))
    at_ref = float(scale_to_load(0.0555, 4000.0, model).a_rel)
    assert at_ref == pytest.approx(np.hypot(0.004, n_ref * 0.05))
    at_2k = float(scale_to_load(0.0555, 2000.0, model).a_rel)
    assert at_2k == pytest.approx(
        np.sqrt(0.004**2 + (n_ref * 0.05) ** 2 + (0.1 * np.log(0.5)) ** 2)
    )
    # the reference-load term is the sensitivity of a to F_ref times its relative error
    e = 1e-6
    moved = ContactLoadModel(reference_load_n=4000.0 * (1 + e))
    a0 = float(scale_to_load(0.0555, 3000.0, ContactLoadModel()).a)
    a1 = float(scale_to_load(0.0555, 3000.0, moved).a)
    sensitivity = float(load_exponent(4000.0, ContactLoadModel()))
    assert (a1 - a0) / a0 / e == pytest.approx(-sensitivity, rel=1e-4)


def test_no_load_no_contact():
    got = scale_to_load(0.0555, [0.0, -100.0], ContactLoadModel())
    np.testing.assert_array_equal(got.a, [0.0, 0.0])
    assert np.all(np.isinf(got.a_rel))


def test_a_rel_enters_mu_std():
    """The returned a_rel is SensorNoise.a_rel: at 2 deg, 3 % in a costs kappa_x*mu*3 %."""
    fz, c_p, mu = 4000.0, 1.2174e7, 1.0
    got = contact_half_length_at_load(fz, 2.4, "new")
    a = float(got.a)
    f = brush_forces(np.deg2rad(2.0), mu, fz, a, c_p)
    quiet = SensorNoise(fy=0.0, mz=0.0, fz=0.0, a_rel=float(got.a_rel))
    e = estimate(f.fy, fz, f.mz, a, EstimatorConfig(noise=quiet))
    assert float(e.mu_std) == pytest.approx(float(e.kappa_x) * float(e.mu) * float(got.a_rel))


def test_validation():
    with pytest.raises(ValueError, match="exponent is required"):
        ContactLoadModel(law="power")
    with pytest.raises(ValueError, match="law = 'linear' is unknown"):
        ContactLoadModel(law="linear")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"reference_load_n = 100\.0 is implausible"):
        ContactLoadModel(reference_load_n=100.0)
