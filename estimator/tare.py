"""Transducer offsets from a stretch recorded with the wheel lifted (input chain step 2).

With the wheel off the ground nothing acts between the road and the tyre, so every
transducer channel (after the axis map, docs/input-chain.md) should read zero; what it
reads is its offset F_0, M_0 of step 2 (``F_T <- F_T - F_0``). Over n samples of a channel
q with mean m_q and sample standard deviation s_q (the spread):

    offset_q = m_q,     standard error of the offset = s_q / sqrt(n_q)

Refusals [O] (one line each, :class:`TareRefusedError`): a stretch is not a lifted wheel when

- |m_Fz| > ``fz_max_n`` (150 N): the tyre carries load. The weight of the wheel outboard
  of the transducer (some 150-250 N for a car wheel) is read too, and taring removes it;
  the chain neglects the wheel's mass (docs/input-chain.md), so that is consistent;
- s_q > ``force_spread_max_n`` (50 N) or ``moment_spread_max_nm`` (5 Nm): the wheel was
  moving or being touched (the transducer's noise is about 10-20 N and 0.5 Nm).

On the ground at standstill Fz is the wheel load and, with camber, Fy is sin(phi) Fz
(step 5), so taring them there would zero the load. The user may tare named channels on
the ground (``channels=``); the load check applies only if fy or fz is among them.
Mx on the ground also reads the spin-axis lever times the load (step 4: d Fz); Mx is not
an estimator input, but its offset then absorbs d Fz.

:func:`calibration_toml` writes a calibration in the format
:func:`estimator.calibration.parse_calibration` reads (text only: no I/O here).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import ArrayLike

from tiremu.estimator.calibration import (
    Calibration,
    LoadedRadius,
    MountingAngles,
    Offsets,
    WheelCalibration,
)
from tiremu.estimator.chain import CHANNELS, FORCES
from tiremu.estimator.contact_load import ContactLoadModel

OFFSET_KEYS: dict[str, str] = {
    "fx": "fx_n", "fy": "fy_n", "fz": "fz_n", "mx": "mx_nm", "my": "my_nm", "mz": "mz_nm",
}  # fmt: skip
LOAD_CHANNELS = frozenset({"fy", "fz"})


class TareRefusedError(ValueError):
    """The stretch cannot be a lifted wheel at rest (one line)."""


@dataclass(frozen=True)
class TareLimits:
    """Thresholds of the refusals [O] (module docstring)."""

    fz_max_n: float = 150.0
    force_spread_max_n: float = 50.0
    moment_spread_max_nm: float = 5.0
    min_samples: int = 10

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"tare limits: {f.name} must be > 0, got {value!r}")

    def spread_max(self, channel: str) -> float:
        return self.force_spread_max_n if channel in FORCES else self.moment_spread_max_nm


@dataclass(frozen=True)
class ChannelTare:
    """One channel: offset (mean), spread (sample standard deviation), samples, std. error."""

    channel: str
    offset: float
    spread: float
    samples: int

    @property
    def stderr(self) -> float:
        return self.spread / float(np.sqrt(self.samples))

    @property
    def unit(self) -> str:
        return "N" if self.channel in FORCES else "Nm"


@dataclass(frozen=True)
class Tare:
    """The tared channels, and the mean Fz of the stretch (the load check)."""

    channels: dict[str, ChannelTare]
    mean_fz: float

    def offsets(self, base: Offsets | None = None) -> Offsets:
        """``base`` (default zero) with the tared channels replaced."""
        values = {OFFSET_KEYS[q]: c.offset for q, c in self.channels.items()}
        return replace(base or Offsets(), **values)


def tare(
    samples: Mapping[str, ArrayLike],
    channels: Sequence[str] = CHANNELS,
    limits: TareLimits | None = None,
) -> Tare:
    """Offsets of ``channels`` from the samples of a stretch (transducer axes, axis-mapped).

    ``samples`` maps channel names to 1-D arrays (they need not be of equal length; Fz is
    always needed for the load check, which applies when fy or fz is tared: naming only
    other channels is the ground tare). Raises :class:`TareRefusedError` (one line) when the
    stretch is not a lifted wheel at rest.
    """
    lim = limits or TareLimits()
    unknown = [q for q in channels if q not in CHANNELS]
    if unknown or not channels:
        raise ValueError(f"channels must be among {', '.join(CHANNELS)}, got {list(channels)}")
    data = {}
    for q in dict.fromkeys((*channels, "fz")):
        if q not in samples:
            raise TareRefusedError(f"no {q} samples in the stretch")
        v = np.asarray(samples[q], dtype=np.float64).reshape(-1)
        v = v[np.isfinite(v)]
        if v.size < lim.min_samples:
            raise TareRefusedError(
                f"only {v.size} {q} samples in the stretch (need {lim.min_samples})"
            )
        data[q] = v
    mean_fz = float(np.mean(data["fz"]))
    named = sorted(LOAD_CHANNELS & set(channels))
    if named and abs(mean_fz) > lim.fz_max_n:
        raise TareRefusedError(
            f"mean Fz = {mean_fz:.0f} N (|Fz| > {lim.fz_max_n:g} N): the wheel was not lifted "
            f"and taring {', '.join(named)} would zero its load; on the ground tare only "
            "named channels without load (--channels fx,mx,my,mz)"
        )
    out = {}
    for q in channels:
        v = data[q]
        spread = float(np.std(v, ddof=1))
        unit = "N" if q in FORCES else "Nm"
        if spread > lim.spread_max(q):
            raise TareRefusedError(
                f"the spread of {q} is {spread:.3g} {unit} (> {lim.spread_max(q):g} {unit}): "
                "the wheel was not at rest and free"
            )
        out[q] = ChannelTare(q, float(np.mean(v)), spread, int(v.size))
    return Tare(out, mean_fz)


# ---------------------------------------------------------------------------------------
# writing a calibration (the format of estimator.calibration.parse_calibration)


def neutral_wheel(loaded_radius_m: float = 0.30) -> WheelCalibration:
    """A wheel calibration with neutral values [O]: no camber, lever or tilt, r_l 0.30 m."""
    return WheelCalibration(
        offsets=Offsets(),
        mounting=MountingAngles(),
        outboard_offset_m=0.0,
        radius=LoadedRadius(loaded_m=loaded_radius_m),
        camber_deg=0.0,
    )


def _num(v: float) -> str:
    """A TOML float with 10 significant digits (far below any calibration's resolution)."""
    text = format(float(v), ".10g")
    return text if ("e" in text or "." in text or "n" in text) else text + ".0"


def _contact_lines(wc: WheelCalibration) -> list[str]:
    """The contact table's values that differ from what the loader derives without them."""
    derived = ContactLoadModel()
    if wc.radius.free_m is not None:
        derived = replace(
            derived,
            free_radius_m=wc.radius.free_m,
            vertical_stiffness_n_per_m=wc.radius.vertical_stiffness_n_per_m or 0.0,
        )
    lines = []
    for f in fields(ContactLoadModel):
        value, default = getattr(wc.contact, f.name), getattr(derived, f.name)
        if value is None or value == default:
            continue
        lines.append(f'{f.name} = "{value}"' if f.name == "law" else f"{f.name} = {_num(value)}")
    return lines


def calibration_toml(
    cal: Calibration,
    *,
    notes: Mapping[str, Mapping[str, str]] | None = None,
    header: Sequence[str] = (),
) -> str:
    """A calibration file; ``notes[wheel][offset key]`` becomes a comment on that line."""
    notes = notes or {}
    out = [f"# {h}" for h in header]
    out.append("covers = [" + ", ".join(f'"{w}"' for w in cal.wheels) + "]")
    if cal.description:
        escaped = cal.description.replace("\\", "\\\\").replace('"', '\\"')
        out.append(f'description = "{escaped}"')
    for w, wc in cal.wheels.items():
        p = f"wheels.{w}"
        out += ["", f"[{p}]"]
        out.append(f"camber_deg = {_num(wc.camber_deg)}")
        out.append(f"outboard_offset_m = {_num(wc.outboard_offset_m)}")
        out += ["", f"[{p}.offsets]"]
        for key in OFFSET_KEYS.values():
            note = notes.get(w, {}).get(key)
            line = f"{key} = {_num(getattr(wc.offsets, key))}"
            out.append(f"{line}  # {note}" if note else line)
        out += ["", f"[{p}.mounting]"]
        out += [f"{f.name} = {_num(getattr(wc.mounting, f.name))}" for f in fields(MountingAngles)]
        out += ["", f"[{p}.radius]"]
        out += [
            f"{f.name} = {_num(getattr(wc.radius, f.name))}"
            for f in fields(LoadedRadius)
            if getattr(wc.radius, f.name) is not None
        ]
        contact = _contact_lines(wc)
        if contact:
            out += ["", f"[{p}.contact]", *contact]
    return "\n".join(out) + "\n"
