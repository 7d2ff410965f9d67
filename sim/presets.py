"""Named TreadSim presets: TOML data under sim/presets/, turned into model inputs.

A preset holds the numerical structure (``ModelOptions``), the default operating point and
the paper's extensions (docs/model.md 2.10): Table 1, KCL(P) and KCT(P) (paper eqs 5, 6), the tread
stiffness by depth (docs/model.md 2.5), the worn-tyre friction factor and the pressure skew eps(P).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from tiremu.sim.errors import ParameterError
from tiremu.sim.extensions import CarcassLaw, ContactTable, SkewLaw, TreadLaw
from tiremu.sim.options import ModelOptions, TireParams
from tiremu.sim.pressure import PressureShape
from tiremu.sim.vertical import VerticalLaw

WEAR_NAMES = {"new": 0.0, "worn": 1.0}


def parse_wear(wear: str | float) -> float:
    """Wear fraction from 'new' (0), 'worn' (1) or a number in [0, 1] [O]."""
    if isinstance(wear, str):
        if wear in WEAR_NAMES:
            return WEAR_NAMES[wear]
        try:
            value = float(wear)
        except ValueError:
            raise ParameterError(
                f"wear must be 'new', 'worn' or a number in [0, 1], got {wear!r}"
            ) from None
    else:
        value = float(wear)
    if not 0.0 <= value <= 1.0:
        raise ParameterError(f"wear fraction must lie in [0, 1], got {value:g}")
    return value


@dataclass(frozen=True)
class Preset:
    """A named set of model choices and tyre data."""

    name: str
    description: str
    options: ModelOptions
    fz: float  # N, default load
    v_c: float  # m/s, default speed
    mu0: float  # friction level of the new tyre
    carcass: CarcassLaw
    tread: TreadLaw
    skew: SkewLaw
    contact: ContactTable
    vertical: VerticalLaw
    trail_form: str  # estimator form used in the assessment

    def half_sizes(
        self, pressure: float, wear: str | float, extrapolate: bool = False
    ) -> tuple[float, float]:
        """(a, b) [m] from Table 1 (docs/model.md 2.10)."""
        return self.contact.half_sizes(pressure, parse_wear(wear), extrapolate)

    def mu_level(self, wear: str | float, mu0: float | None = None) -> float:
        """mu0 of the tyre at this wear: new level times the wear factor (docs/model.md 2.10)."""
        return (self.mu0 if mu0 is None else mu0) * self.tread.friction_factor(parse_wear(wear))

    def tire(
        self,
        pressure: float,
        wear: str | float = "new",
        *,
        fz: float | None = None,
        v_c: float | None = None,
        mu0: float | None = None,
        extrapolate: bool = False,
    ) -> TireParams:
        """Tyre state at an inflation pressure [bar] and wear (docs/model.md 2.10, 2.11).

        The contact half-length is Table 1's; use :meth:`vertical` for a load-dependent one.
        """
        w = parse_wear(wear)
        if not (np.isfinite(pressure) and pressure > 0.0):
            raise ParameterError(f"pressure must be > 0 bar, got {pressure!r}")
        a, b = self.contact.half_sizes(pressure, w, extrapolate)
        kcl, kct = self.carcass.kcl(pressure), self.carcass.kct(pressure)
        if not (kcl > 0.0 and kct > 0.0):
            raise ParameterError(f"carcass stiffness is not positive at {pressure:g} bar")
        load = self.fz if fz is None else fz
        if not (np.isfinite(load) and load > 0.0):
            raise ParameterError(f"vertical load must be > 0 N, got {load!r}")
        return TireParams(
            fz=load,
            a=a,
            b=b,
            c_p=self.tread.stiffness(w),
            mu0=self.mu_level(w, mu0),
            v_c=self.v_c if v_c is None else v_c,
            kcl=kcl,
            kct=kct,
            c_bend=self.carcass.c_bend,
            epsilon=self.skew.epsilon(pressure),
        )


def preset_names() -> list[str]:
    """Names of the presets shipped in sim/presets/."""
    files = resources.files("tiremu.sim") / "presets"
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def load_preset(name_or_path: str | Path) -> Preset:
    """Load a shipped preset by name, or any preset TOML file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        if not path.is_file():
            raise ParameterError(f"preset file {str(path)!r} does not exist")
        text = path.read_text()
    else:
        name = str(name_or_path)
        if name not in preset_names():
            raise ParameterError(f"unknown preset {name!r}; known: {', '.join(preset_names())}")
        text = (resources.files("tiremu.sim") / "presets" / f"{name}.toml").read_text()
    try:
        return preset_from_dict(tomllib.loads(text))
    except (KeyError, TypeError, tomllib.TOMLDecodeError) as err:
        raise ParameterError(f"preset {str(name_or_path)!r} is malformed: {err}") from err


def preset_from_dict(d: dict[str, Any]) -> Preset:
    """Build a preset from its parsed TOML."""
    m = d["model"]
    options = ModelOptions(
        n=int(m["n"]),
        row_length_ratios=tuple(float(r) for r in m["row_length_ratios"]),
        row_offsets=tuple(float(r) for r in m["row_offsets"]),
        load_share=m["load_share"],
        shape=PressureShape(m["pressure"], **m.get("pressure_params", {})),
        a_mu=float(m["a_mu"]),
        mu_static_ratio=float(m["mu_static_ratio"]),
        omega=float(m["omega"]),
        rtol=float(m["rtol"]),
        atol=float(m["atol"]),
        max_iter=int(m["max_iter"]),
    )
    op, c = d["operating"], d["contact"]
    return Preset(
        name=str(d["name"]),
        description=str(d.get("description", "")),
        options=options,
        fz=float(op["fz"]),
        v_c=float(op["v_c"]),
        mu0=float(op["mu0"]),
        carcass=CarcassLaw(**{k: float(v) for k, v in d["carcass"].items()}),
        tread=TreadLaw(**{k: float(v) for k, v in d["tread"].items()}),
        skew=SkewLaw(**{k: float(v) for k, v in d["skew"].items()}),
        contact=ContactTable(
            pressure=tuple(c["pressure"]),
            length_new=tuple(c["length_new"]),
            width_new=tuple(c["width_new"]),
            length_worn=tuple(c["length_worn"]),
            width_worn=tuple(c["width_worn"]),
        ),
        vertical=VerticalLaw(**{k: float(v) for k, v in d["vertical"].items()}),
        trail_form=str(d["estimator"]["trail_form"]),
    )
