"""Contact half-length under load, and its relative uncertainty (input chain, issue item 4).

Table 1 (docs/model.md 2.10, :mod:`estimator.contact`) gives the half-length a_ref at one load,
F_ref ~ 4 kN (the load is not stated; 4 kN is consistent with the mean contact pressure,
docs/model.md 2.10 [D]). At another load Fz the half-length is that value times a load law g,
normalised so that Table 1 is reproduced exactly at F_ref:

    a(Fz) = a_ref * g(Fz) / g(F_ref)                                        (1)

with the tyre's radial deflection rho = Fz / k_z (linear vertical stiffness k_z) and the
free radius r0. The laws (``ContactLoadModel.law``):

- ``"de-hoogh"`` (default): g = r0 (0.4 rho/r0 + 0.9 sqrt(rho/r0)), i.e.
  a = 0.4 r0 (rho/r0 + 2.25 sqrt(rho/r0)). Source: de Hoogh's pressure TreadSim variant
  ``ftreadsim.m`` (spec, "Main sources read"), also in ``xissburg/edyn``
  ``src/edyn/util/tire.cpp`` (``row_half_length``). It is the MF-Swift form
  a = r0 (q2 rho/r0 + q1 sqrt(rho/r0)) with q1 = 0.9, q2 = 0.4.
- ``"chord"``: g = sqrt(2 r0 rho - rho^2), the half chord of a circle of radius r0 cut at
  depth rho by the flat road (pure geometry; a real tyre's footprint is not this chord,
  which is why (1) keeps only its load dependence).
- ``"power"``: g = Fz^n with a given exponent n (no default: a cited value must be given).
  For reference, the chord gives n -> 1/2 at small deflection, and a footprint whose mean
  pressure equals the inflation pressure at constant width gives n = 1 [D].
- ``"fixed"``: g = 1, the Table 1 value at every load (the chain-off reference).

Local load exponent [D] (the log-slope, used for the uncertainty):

    n(Fz) = d ln g / d ln Fz
          = (0.4 s^2 + 0.45 s) / (0.4 s^2 + 0.9 s), s = sqrt(rho/r0)      de-hoogh
          = (r0 - rho) / (2 r0 - rho)                                      chord
          = n                                                              power
          = 0                                                              fixed

Relative uncertainty (one sigma, first order, independent terms [O]):

    a_rel^2 = table_rel^2 + (n(F_ref) * reference_load_rel)^2
              + (slope_std * ln(Fz / F_ref))^2                              (2)

- table_rel: Table 1 gives 2a to 1 mm: half a step, 0.5 mm, is 0.45 % of 2a = 11.1 cm.
- reference_load_rel: the unknown Table 1 load F_ref; a relative error e in F_ref scales
  every a by g(F_ref)/g(F_ref (1 + e)), that is by -n(F_ref) e to first order.
- slope_std: the law's own error, as an error in the log-slope; it grows with the distance
  in ln Fz from the one load where Table 1 anchors the law.

The result is meant for ``SensorNoise.a_rel`` (docs/model.md 1.5: d ln mu / d ln a = -kappa_x).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.estimator.contact import Wear, contact_half_length

FloatArray = NDArray[np.float64]
Law = Literal["de-hoogh", "chord", "power", "fixed"]
LAWS: tuple[str, ...] = get_args(Law)

# de Hoogh / ftreadsim.m coefficients: a = r0 (Q2 rho/r0 + Q1 sqrt(rho/r0))
_Q1 = 0.4 * 2.25
_Q2 = 0.4


@dataclass(frozen=True)
class ContactLoadModel:
    """The load law (1) and the uncertainty terms (2); defaults [O] for a 205/55 R16.

    free_radius_m: 205/55 R16 design radius, 8 in * 25.4 + 0.55 * 205 mm = 0.316 m.
    vertical_stiffness_n_per_m: a typical passenger-car value [O]; only the de-hoogh and
    chord laws use r0 and k_z, and through (1) only their ratio to the load matters.
    """

    law: Law = "de-hoogh"
    reference_load_n: float = 4000.0
    exponent: float | None = None  # the "power" law's n (required for it, unused otherwise)
    free_radius_m: float = 0.316
    vertical_stiffness_n_per_m: float = 2.2e5
    table_rel: float = 0.0045
    reference_load_rel: float = 0.05
    slope_std: float = 0.1

    def __post_init__(self) -> None:
        problems = contact_model_problems(self)
        if problems:
            raise ValueError(f"contact load model: {problems[0]}")


# (field, low, high, rule) for the numeric fields; shared with the calibration loader
CONTACT_LIMITS: dict[str, tuple[float, float, str]] = {
    "reference_load_n": (1000.0, 10000.0, "1000 <= F_ref <= 10000 N"),
    "exponent": (0.0, 1.5, "0 <= n <= 1.5"),
    "free_radius_m": (0.15, 0.5, "0.15 <= r0 <= 0.5 m"),
    "vertical_stiffness_n_per_m": (5.0e4, 2.0e6, "5e4 <= k_z <= 2e6 N/m"),
    "table_rel": (0.0, 0.2, "0 <= table_rel <= 0.2"),
    "reference_load_rel": (0.0, 0.5, "0 <= reference_load_rel <= 0.5"),
    "slope_std": (0.0, 1.0, "0 <= slope_std <= 1"),
}


def contact_model_problems(model: ContactLoadModel) -> list[str]:
    """Every implausible field of ``model`` as 'name = value is implausible (rule)'."""
    problems = []
    if model.law not in LAWS:
        problems.append(f"law = {model.law!r} is unknown (expected one of {', '.join(LAWS)})")
    if model.law == "power" and model.exponent is None:
        problems.append("exponent is required by the 'power' law")
    for name, (lo, hi, rule) in CONTACT_LIMITS.items():
        value = getattr(model, name)
        if value is None:
            continue
        if not (np.isfinite(value) and lo <= value <= hi):
            problems.append(f"{name} = {value!r} is implausible ({rule})")
    return problems


@dataclass(frozen=True)
class ContactLength:
    """Half-length a [m] at the given loads and its relative one-sigma uncertainty a_rel."""

    a: FloatArray
    a_rel: FloatArray


def _shape(fz: FloatArray, model: ContactLoadModel) -> FloatArray:
    """g(Fz) of (1); Fz <= 0 gives g = 0 (no contact) for the load-dependent laws."""
    f = np.maximum(fz, 0.0)
    if model.law == "fixed":
        return np.ones_like(f)
    if model.law == "power":
        assert model.exponent is not None
        return np.asarray(f**model.exponent)
    r0 = model.free_radius_m
    rho = np.minimum(f / model.vertical_stiffness_n_per_m, r0)
    if model.law == "chord":
        return np.asarray(np.sqrt(2.0 * r0 * rho - rho * rho))
    return np.asarray(r0 * (_Q2 * rho / r0 + _Q1 * np.sqrt(rho / r0)))


def load_exponent(fz: ArrayLike, model: ContactLoadModel) -> FloatArray:
    """The local log-slope n(Fz) = d ln g / d ln Fz of the law (module docstring)."""
    f = np.asarray(fz, dtype=np.float64)
    if model.law == "fixed":
        return np.zeros_like(f)
    if model.law == "power":
        assert model.exponent is not None
        return np.full_like(f, model.exponent)
    r0 = model.free_radius_m
    rho = f / model.vertical_stiffness_n_per_m
    if model.law == "chord":
        return np.asarray((r0 - rho) / (2.0 * r0 - rho))
    s = np.sqrt(rho / r0)
    return np.asarray((_Q2 * s * s + 0.5 * _Q1 * s) / (_Q2 * s * s + _Q1 * s))


def half_length_at_load(a_ref: ArrayLike, fz: ArrayLike, model: ContactLoadModel) -> FloatArray:
    """a at load Fz [N] from the half-length a_ref [m] at the model's F_ref: eq (1)."""
    f = np.asarray(fz, dtype=np.float64)
    return np.asarray(np.asarray(a_ref, dtype=np.float64) * _shape(f, model) / _g_ref(model))


@functools.lru_cache(maxsize=64)
def _g_ref(model: ContactLoadModel) -> FloatArray:
    """g(F_ref) of (1), once per model (a frozen value: never changed in place)."""
    g = _shape(np.asarray(model.reference_load_n, dtype=np.float64), model)
    g.flags.writeable = False
    return g


def scale_to_load(a_ref: ArrayLike, fz: ArrayLike, model: ContactLoadModel) -> ContactLength:
    """a at load Fz [N] from the half-length a_ref [m] at the model's F_ref, and its relative
    uncertainty: eqs (1), (2)."""
    f = np.asarray(fz, dtype=np.float64)
    ref = model.reference_load_n
    a = half_length_at_load(a_ref, f, model)
    n_ref = load_exponent(ref, model)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_load = np.log(f / ref)
    a_rel = np.sqrt(
        model.table_rel**2
        + (n_ref * model.reference_load_rel) ** 2
        + (model.slope_std * log_load) ** 2
    )
    a_rel = np.where(f > 0.0, a_rel, np.inf)
    a, a_rel = np.broadcast_arrays(a, a_rel)
    return ContactLength(np.asarray(a, dtype=np.float64), np.asarray(a_rel, dtype=np.float64))


def contact_half_length_at_load(
    fz: ArrayLike,
    pressure_bar: ArrayLike,
    wear: Wear = "new",
    model: ContactLoadModel | None = None,
    *,
    extrapolate: bool = False,
) -> ContactLength:
    """Table 1 (docs/model.md 2.10) at the pressure and wear, moved to the load Fz [N] by (1)."""
    a_ref = contact_half_length(pressure_bar, wear, extrapolate=extrapolate)
    return scale_to_load(a_ref, fz, model or ContactLoadModel())
