"""Per-wheel calibration of the input chain, and its TOML loader with strict validation.

A calibration file (docs/input-chain.md has a complete example) names the wheels it covers
and has one table per wheel::

    covers = ["FR"]
    description = "..."                 # optional

    [wheels.FR]
    camber_deg = -1.0                   # static camber, ISO 8855: top outward > 0 (both sides)
    outboard_offset_m = 0.055           # transducer centre outboard of the wheel centre plane

    [wheels.FR.offsets]                 # read by the transducer at zero load, in its axes
    fx_n = 0.0                          # after the axis map (internal ISO orientation)
    fy_n = 0.0
    fz_n = 0.0
    mx_nm = 0.0
    my_nm = 0.0
    mz_nm = 0.0

    [wheels.FR.mounting]                # transducer axes relative to the wheel axes [deg],
    roll_deg = 0.0                      # applied roll about x, then pitch about the new y,
    pitch_deg = 0.0                     # then yaw about the newest z (estimator.chain)
    yaw_deg = 0.0

    [wheels.FR.radius]                  # loaded radius: either fixed ...
    loaded_m = 0.300
    # ... or from the radial load: free_m = 0.316 and vertical_stiffness_n_per_m = 2.2e5

    [wheels.FR.contact]                 # optional: estimator.contact_load.ContactLoadModel
    law = "de-hoogh"

Every value except the ``contact`` table must be given (write 0.0 where it is zero): a
forgotten offset must not silently become zero. Signs that differ between sides are stated
once, in "outboard" / "top outward" terms, and mirrored by :func:`side_sign`.

Errors are a ``ValueError`` with one line naming the file and the key path, e.g.
``cal.toml: wheels.FR.mounting.roll_deg = 7.0 is implausible (|angle| <= 5 deg)``.
The plausibility limits are our own choices [O].
"""

from __future__ import annotations

import tomllib
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.dbc import WHEELS
from tiremu.estimator.contact_load import CONTACT_LIMITS, LAWS, ContactLoadModel

FloatArray = NDArray[np.float64]

LEFT_WHEELS: frozenset[str] = frozenset({"FL", "RL"})

# key -> (low, high, rule) for every number in a wheel's tables [O]
_FORCE = (-2000.0, 2000.0, "|offset| <= 2000 N")
_MOMENT = (-500.0, 500.0, "|offset| <= 500 Nm")
_ANGLE = (-5.0, 5.0, "|angle| <= 5 deg")
OFFSET_LIMITS: dict[str, tuple[float, float, str]] = {
    "fx_n": _FORCE,
    "fy_n": _FORCE,
    "fz_n": _FORCE,
    "mx_nm": _MOMENT,
    "my_nm": _MOMENT,
    "mz_nm": _MOMENT,
}
MOUNTING_LIMITS: dict[str, tuple[float, float, str]] = {
    "roll_deg": _ANGLE,
    "pitch_deg": _ANGLE,
    "yaw_deg": _ANGLE,
}
WHEEL_LIMITS: dict[str, tuple[float, float, str]] = {
    "camber_deg": (-10.0, 10.0, "|camber| <= 10 deg"),
    "outboard_offset_m": (-0.2, 0.2, "|offset| <= 0.2 m"),
}
RADIUS_LIMITS: dict[str, tuple[float, float, str]] = {
    "loaded_m": (0.15, 0.5, "0.15 <= r_l <= 0.5 m"),
    "free_m": (0.15, 0.5, "0.15 <= r0 <= 0.5 m"),
    "vertical_stiffness_n_per_m": (5.0e4, 2.0e6, "5e4 <= k_z <= 2e6 N/m"),
}


def side_sign(wheel: str) -> int:
    """+1 for a right wheel (FR, RR), -1 for a left wheel (FL, RL).

    ISO 8855 y points left, so "outboard" is -y on the right and +y on the left, and the
    right-handed rotation about x that tilts the top of a wheel outward by gamma is
    +gamma on the right and -gamma on the left (docs/input-chain.md).
    """
    if wheel not in WHEELS:
        raise ValueError(f"unknown wheel {wheel!r}; expected one of {', '.join(WHEELS)}")
    return -1 if wheel in LEFT_WHEELS else 1


def _check(value: float, lo: float, hi: float, rule: str, path: str) -> None:
    if not (np.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{path} = {value!r} is implausible ({rule})")


def _check_fields(obj: object, limits: Mapping[str, tuple[float, float, str]], name: str) -> None:
    for key, (lo, hi, rule) in limits.items():
        value = getattr(obj, key)
        if value is not None:
            _check(value, lo, hi, rule, f"{name}.{key}")


@dataclass(frozen=True)
class Offsets:
    """Static offsets [N, Nm] in the transducer's axes after the axis map."""

    fx_n: float = 0.0
    fy_n: float = 0.0
    fz_n: float = 0.0
    mx_nm: float = 0.0
    my_nm: float = 0.0
    mz_nm: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self, OFFSET_LIMITS, "offsets")

    def as_array(self) -> FloatArray:
        """(fx, fy, fz, mx, my, mz)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)


@dataclass(frozen=True)
class MountingAngles:
    """The transducer's axes relative to the wheel axes [deg]: roll, then pitch, then yaw."""

    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self, MOUNTING_LIMITS, "mounting")


@dataclass(frozen=True)
class LoadedRadius:
    """Loaded radius r_l [m]: fixed (``loaded_m``), or r0 - Fz/k_z from the radial load.

    With ``free_m`` = r0 and ``vertical_stiffness_n_per_m`` = k_z (a linear radial spring):

        r_l = r0 - max(Fz_W, 0) / k_z

    where Fz_W is the force along the wheel plane's z axis (the radial load, in wheel axes:
    it is the component that compresses the tyre along the radius to the contact centre).
    """

    loaded_m: float | None = None
    free_m: float | None = None
    vertical_stiffness_n_per_m: float | None = None

    def __post_init__(self) -> None:
        fixed = self.loaded_m is not None
        spring = self.free_m is not None or self.vertical_stiffness_n_per_m is not None
        complete = self.free_m is not None and self.vertical_stiffness_n_per_m is not None
        if fixed == spring or (spring and not complete):
            raise ValueError(
                "radius needs loaded_m, or free_m and vertical_stiffness_n_per_m (not both)"
            )
        _check_fields(self, RADIUS_LIMITS, "radius")

    def at_load(self, fz_wheel: ArrayLike) -> FloatArray:
        """r_l [m] at the radial load Fz_W [N] (broadcast over samples)."""
        fz = np.asarray(fz_wheel, dtype=np.float64)
        if self.loaded_m is not None:
            return np.full_like(fz, self.loaded_m)
        assert self.free_m is not None and self.vertical_stiffness_n_per_m is not None
        return np.asarray(self.free_m - np.maximum(fz, 0.0) / self.vertical_stiffness_n_per_m)


@dataclass(frozen=True)
class WheelCalibration:
    """Everything the input chain needs to know about one instrumented wheel."""

    offsets: Offsets
    mounting: MountingAngles
    outboard_offset_m: float
    radius: LoadedRadius
    camber_deg: float
    contact: ContactLoadModel = field(default_factory=ContactLoadModel)

    def __post_init__(self) -> None:
        _check_fields(self, WHEEL_LIMITS, "wheel")


@dataclass(frozen=True)
class Calibration:
    """Calibrations by wheel name, with the file they came from."""

    wheels: Mapping[str, WheelCalibration]
    source: str = "<memory>"
    description: str = ""

    def __post_init__(self) -> None:
        for wheel in self.wheels:
            side_sign(wheel)

    def wheel(self, name: str) -> WheelCalibration:
        """One wheel's calibration; a ValueError names the file if it is not covered."""
        try:
            return self.wheels[name]
        except KeyError:
            raise ValueError(
                f"{self.source}: wheels.{name} is missing "
                f"(the file covers {', '.join(self.wheels) or 'no wheel'})"
            ) from None


# ---------------------------------------------------------------------------------------
# loader


class _Reader:
    """Walks the parsed TOML, raising one-line errors that name the file and the key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, message: str) -> ValueError:
        return ValueError(f"{self.source}: {message}")

    def table(self, data: Any, path: str) -> dict[str, Any]:
        if not isinstance(data, dict):
            raise self.fail(f"{path} must be a table, got {data!r}")
        return data

    def keys(
        self,
        data: Mapping[str, Any],
        path: str,
        allowed: Collection[str],
        required: Collection[str],
    ) -> None:
        prefix = f"{path}." if path else ""
        for key in data:
            if key not in allowed:
                raise self.fail(
                    f"{prefix}{key} is an unknown key (expected one of {', '.join(allowed)})"
                )
        for key in required:
            if key not in data:
                raise self.fail(f"{prefix}{key} is missing")

    def number(self, data: Mapping[str, Any], key: str, path: str, limits: Any) -> float:
        value = data[key]
        full = f"{path}.{key}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(f"{full} = {value!r} must be a number")
        lo, hi, rule = limits
        try:
            _check(float(value), lo, hi, rule, full)
        except ValueError as err:
            raise self.fail(str(err)) from None
        return float(value)

    def numbers(
        self, data: Any, path: str, limits: Mapping[str, Any], optional: bool = False
    ) -> dict[str, float]:
        table = self.table(data, path)
        self.keys(table, path, limits, () if optional else limits)
        return {k: self.number(table, k, path, limits[k]) for k in table}


def _radius(r: _Reader, data: Any, path: str) -> LoadedRadius:
    values = r.numbers(data, path, RADIUS_LIMITS, optional=True)
    try:
        return LoadedRadius(**values)
    except ValueError as err:
        raise r.fail(f"{path}: {err}") from None


def _contact(r: _Reader, data: Any, path: str, radius: LoadedRadius) -> ContactLoadModel:
    table = r.table(data, path)
    r.keys(table, path, ("law", *CONTACT_LIMITS), ())
    kwargs: dict[str, Any] = {}
    # one tyre, one stiffness: a spring radius also sets the deflection laws' r0 and k_z
    if radius.free_m is not None:
        kwargs["free_radius_m"] = radius.free_m
        kwargs["vertical_stiffness_n_per_m"] = radius.vertical_stiffness_n_per_m
    for key in table:
        if key == "law":
            if table[key] not in LAWS:
                raise r.fail(
                    f"{path}.law = {table[key]!r} is unknown (expected one of {', '.join(LAWS)})"
                )
            kwargs["law"] = table[key]
        else:
            kwargs[key] = r.number(table, key, path, CONTACT_LIMITS[key])
    if kwargs.get("law") == "power" and "exponent" not in kwargs:
        raise r.fail(f"{path}.exponent is missing (required by law = 'power')")
    return ContactLoadModel(**kwargs)


def _wheel(r: _Reader, data: Any, path: str) -> WheelCalibration:
    table = r.table(data, path)
    sections = ("offsets", "mounting", "radius")
    r.keys(table, path, (*WHEEL_LIMITS, *sections, "contact"), (*WHEEL_LIMITS, *sections))
    scalars = {k: r.number(table, k, path, WHEEL_LIMITS[k]) for k in WHEEL_LIMITS}
    radius = _radius(r, table["radius"], f"{path}.radius")
    return WheelCalibration(
        offsets=Offsets(**r.numbers(table["offsets"], f"{path}.offsets", OFFSET_LIMITS)),
        mounting=MountingAngles(
            **r.numbers(table["mounting"], f"{path}.mounting", MOUNTING_LIMITS)
        ),
        outboard_offset_m=scalars["outboard_offset_m"],
        radius=radius,
        camber_deg=scalars["camber_deg"],
        contact=_contact(r, table.get("contact", {}), f"{path}.contact", radius),
    )


def parse_calibration(
    data: Mapping[str, Any], *, required: Collection[str], source: str = "<memory>"
) -> Calibration:
    """A :class:`Calibration` from parsed TOML; ``required`` wheels must be covered."""
    for wheel in required:
        side_sign(wheel)
    r = _Reader(source)
    top = r.table(dict(data), "the file")
    r.keys(top, "", ("covers", "description", "wheels"), ("covers", "wheels"))
    covers = top["covers"]
    if not (isinstance(covers, list) and all(isinstance(w, str) for w in covers)):
        raise r.fail(f"covers = {covers!r} must be a list of wheel names")
    for wheel in covers:
        if wheel not in WHEELS:
            raise r.fail(f"covers: {wheel!r} is not a wheel (expected {', '.join(WHEELS)})")
    if len(set(covers)) != len(covers):
        raise r.fail(f"covers = {covers!r} lists a wheel twice")
    description = top.get("description", "")
    if not isinstance(description, str):
        raise r.fail(f"description = {description!r} must be a string")
    for wheel in required:
        if wheel not in covers:
            raise r.fail(
                f"wheels.{wheel} is missing (required: {', '.join(required)}; "
                f"the file covers {', '.join(covers) or 'no wheel'})"
            )
    tables = r.table(top["wheels"], "wheels")
    r.keys(tables, "wheels", WHEELS, ())
    for wheel in tables:
        if wheel not in covers:
            raise r.fail(f"wheels.{wheel} is not listed in covers = {covers!r}")
    for wheel in covers:
        if wheel not in tables:
            raise r.fail(f"wheels.{wheel} is missing (covers lists it)")
    wheels = {w: _wheel(r, tables[w], f"wheels.{w}") for w in covers}
    return Calibration(wheels=wheels, source=source, description=description)


def load_calibration(path: str | Path, *, required: Collection[str]) -> Calibration:
    """Read and validate a calibration TOML file (the only I/O in estimator/)."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as err:
        raise ValueError(f"{source}: cannot read: {err.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise ValueError(f"{source}: not UTF-8 text at byte {err.start}") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{source}: not valid TOML: {err}") from None
    return parse_calibration(data, required=required, source=source)
