"""The paper's section 4 (sensitivity of the estimate) extended to the input chain.

The paper asks how the estimation error mu_err = mu_act - mu_est (paper eq 6, > 0: under-
estimation) depends on slip angle when the tyre differs from the brush model. Here the tyre
is the simulator's, and what differs is the *measurement*: for each input-chain parameter
the transducer reads the tyre's contact-patch loads through an installation
(:class:`sim.faults.SensorFaults`, inverse chain), and the estimator gets them back through
an input chain that either ignores the parameter (assumes it zero, i.e. is wrong by the
whole value) or knows it (compensates). Spec 1.5 says why the error is largest at small
slip: the information about mu is in the second-order trail deficit a|Fy| - 3|Mz|, so

    d ln mu / d ln|Mz| = kappa_x,   d ln mu / d ln a = -kappa_x,   kappa_x ~ 0.5/(theta tan a)

and an absolute error in Mz, Fy or a is amplified as 1/alpha^2 (docs/model.md 1.5, 3.3).

Parameters and their sizes [O] (plausible magnitudes, docs/input-chain.md):

- camber +-1 deg: Fy_W = cos(phi) Fy_R + sin(phi) Fz_R, ~70 N per degree at 4 kN (step 5);
  geometric only, the tyre model has no camber thrust (sim.faults);
- mounting roll +-0.5 deg (mixes Fz into Fy) and pitch +-0.1 deg (mixes Mx ~ r_l Fy into
  Mz: ~1 Nm per 0.06 deg, step 3);
- Fy offset +-80 N and Mz offset +-2 Nm (step 2; docs/model.md 3.3's rows);
- spin-axis lever d = 55 mm: Mz_C = Mz_T + d Fx (step 4). It acts only with a
  longitudinal force; the study adds Fx = +-0.02 Fz (traction, braking) to the contact
  loads. The tyre model is pure side slip, so its Fy and Mz do not respond to that Fx:
  only the chain sees it;
- contact length +-5 % (docs/model.md 3.3's rows);
- load: at 2.5 and 6 kN the true half-length follows the simulator's vertical law
  (sim.vertical); the estimator uses Table 1 (the 4 kN value, load ignored), or the load
  law of estimator.contact_load with the simulator's vertical stiffness (compensated), or
  with the law's default stiffness (a wrong stiffness);
- residual Fy_0 = +-50 N with Mz_0 = +-1 Nm at zero slip (conicity, ply steer),
  compensated by subtracting known offsets (estimator.residual.ResidualOffsets).

The operating point is the faithful preset (config F of docs/model.md 3.3), new tyre, 2.4 bar,
Fz = 4 kN, on the front-right wheel in a left-hand turn (ISO alpha < 0, Fy > 0, Mz < 0:
the signs of docs/model.md 3.3's table); the figures plot |alpha|.

The combined case is the acceptance scenario: a clockwise skid pad (sim.scenarios) with
camber, transducer offsets, mounting tilts and the lever on both front wheels, and the
load transfer of the manoeuvre. Errors do not simply add (the estimator is nonlinear in
x_pa, docs/model.md 1.5): the report compares the combined error with the sum of the single-fault
errors (superposition).

Every result is reduced to a :class:`sim.assessment.Check` against the clean case's
tolerance of the assessment, P3 (docs/model.md 3.2): |mu_err| <= 0.10 on [2, 15] deg and <= 0.05
on [3, 15] deg, over the samples the estimator accepts (status VALID or FULL_SLIDING: the
gates of estimator.EstimatorConfig).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiremu.estimator import EstimatorConfig, Status, estimate
from tiremu.estimator.calibration import MountingAngles, Offsets
from tiremu.estimator.chain import ChainSteps, InputChain
from tiremu.estimator.contact_load import ContactLoadModel, contact_half_length_at_load
from tiremu.estimator.residual import ResidualOffsets
from tiremu.sim.assessment import Check, mu_actual
from tiremu.sim.faults import SensorFaults, six_channel_sensors, transducer_values
from tiremu.sim.model import solve
from tiremu.sim.presets import load_preset
from tiremu.sim.scenarios import ScenarioConfig, ScenarioResult, skid_pad

FloatArray = NDArray[np.float64]
DEG = np.pi / 180.0
TOL_2, TOL_3 = 0.10, 0.05  # P3 (docs/model.md 3.2): the assessment's tolerance for the clean case
BOUND = "<= 0.10 on [2, 15] deg and <= 0.05 on [3, 15] deg (P3, the clean tolerance)"
ACCEPTED = (Status.VALID, Status.FULL_SLIDING)
Kind = str  # "clean" | "ignored" | "wrong" | "compensated"


@dataclass(frozen=True)
class SensitivityConfig:
    """Operating point and fault sizes of the study [O] (module docstring)."""

    preset: str = "faithful"
    pressure: float = 2.4
    wear: str = "new"
    fz_n: float = 4000.0
    alpha_max_deg: float = 15.0
    alpha_step_deg: float = 0.05
    wheel: str = "FR"
    camber_deg: float = 1.0
    roll_deg: float = 0.5
    pitch_deg: float = 0.1
    fy_offset_n: float = 80.0
    mz_offset_nm: float = 2.0
    lever_m: float = 0.055
    fx_ratio: float = 0.02
    a_rel_error: float = 0.05
    loads_n: tuple[float, ...] = (2500.0, 6000.0)
    residual_fy_n: float = 50.0
    residual_mz_nm: float = 1.0

    def alpha(self) -> FloatArray:
        """|alpha| grid [rad]: from one step to alpha_max."""
        n = round(self.alpha_max_deg / self.alpha_step_deg)
        return np.asarray(np.round(self.alpha_step_deg * np.arange(1, n + 1), 10) * DEG)


@dataclass(frozen=True)
class Curve:
    """mu_err (paper eq 6) against |alpha| for one way of (mis)handling a parameter."""

    label: str
    kind: Kind
    alpha_deg: FloatArray  # |alpha|
    err: FloatArray  # mu_act - mu_est; NaN where the estimator has no root
    status: NDArray[np.uint8]

    def accepted(self, lo: float, hi: float = np.inf) -> NDArray[np.bool_]:
        """Samples in lo <= |alpha| <= hi [deg] that pass the estimator's gates."""
        ok = np.isin(self.status, [int(s) for s in ACCEPTED])
        return np.asarray(ok & (self.alpha_deg >= lo - 1e-9) & (self.alpha_deg <= hi + 1e-9))

    def max_abs(self, lo: float, hi: float = np.inf) -> float:
        """max |mu_err| over the accepted samples in [lo, hi] deg (0 if there are none)."""
        m = self.accepted(lo, hi)
        return float(np.max(np.abs(self.err[m]))) if m.any() else 0.0

    def at(self, alpha_deg: float) -> float:
        """mu_err at |alpha| [deg], linear between samples (NaN where there is no root)."""
        return float(np.interp(alpha_deg, self.alpha_deg, self.err))

    def check(self, study: str, finding: str, preset: str) -> Check:
        """The curve against the clean tolerance (P3), the accepted share of [2, 15] deg."""
        e2, e3 = self.max_abs(2.0, 15.0), self.max_abs(3.0, 15.0)
        window = (self.alpha_deg >= 2.0 - 1e-9) & (self.alpha_deg <= 15.0 + 1e-9)
        share = float(np.count_nonzero(self.accepted(2.0, 15.0)) / max(1, window.sum()))
        return Check(
            f"{study}: {self.label}",
            f"{finding} [{self.kind}]; measured = max |mu_err| on [2, 15], on [3, 15] deg, "
            "accepted share of [2, 15] deg",
            [e2, e3, share],
            BOUND,
            e2 <= TOL_2 and e3 <= TOL_3 and share > 0.0,
            preset,
        )


@dataclass(frozen=True)
class Study:
    """One parameter: its curves (clean reference first)."""

    key: str
    title: str
    finding: str
    curves: tuple[Curve, ...]


@dataclass(frozen=True)
class _Base:
    """The tyre's contact-patch loads on the |alpha| grid at one load (ISO, alpha < 0)."""

    alpha: FloatArray  # |alpha| rad
    truth: dict[str, FloatArray]  # fx, fy, fz, mz at the contact centre, road axes
    mu_act: FloatArray


def _base(cfg: SensitivityConfig, fz: float) -> _Base:
    """Steady states of the preset at load fz with the simulator's contact length a(fz)."""
    preset = load_preset(cfg.preset)
    tire = preset.tire(cfg.pressure, cfg.wear)
    a_ref = float(np.asarray(tire.a))
    a = float(preset.vertical.half_length(fz, a_ref))
    tire = tire.with_(fz=fz, a=a)
    al = cfg.alpha()
    s = solve(al, tire, preset.options)  # Pacejka alpha > 0 = ISO alpha < 0, same Fy, Mz
    mu = mu_actual(al, np.asarray(tire.mu0), preset.options.a_mu, np.asarray(tire.v_c))
    fz_arr = np.full(al.shape, fz)
    truth = {"fx": np.zeros_like(al), "fy": s.fy, "fz": fz_arr, "mz": s.mz}
    return _Base(al, truth, mu)


def matched_contact_law(cfg_preset: str, pressure: float, wear: str) -> ContactLoadModel:
    """The estimator's load law (de-hoogh) with the simulator's r0 and vertical stiffness."""
    preset = load_preset(cfg_preset)
    a_ref = float(np.asarray(preset.tire(pressure, wear).a))
    law = preset.vertical
    return ContactLoadModel(
        law="de-hoogh",
        reference_load_n=law.fz_ref,
        free_radius_m=law.r0,
        vertical_stiffness_n_per_m=law.vertical_stiffness(a_ref),
    )


FIXED = ContactLoadModel(law="fixed")


@dataclass(frozen=True)
class Handling:
    """How the estimator side treats the readings: its chain, contact law and corrections."""

    believed: SensorFaults | None  # the calibration it uses; None: chain off (pass-through)
    law: ContactLoadModel = FIXED
    a_scale: float = 1.0
    residual: ResidualOffsets | None = None


def estimate_errors(
    truth: Mapping[str, FloatArray],
    mu_act: FloatArray,
    wheel: str,
    faults: SensorFaults,
    how: Handling,
    pressure: float,
    wear: str,
    estimator: EstimatorConfig | None = None,
) -> tuple[FloatArray, NDArray[np.uint8]]:
    """mu_err and status: truth -> transducer (faults) -> chain (how) -> estimator."""
    sensor = transducer_values(truth, wheel, faults)
    if how.believed is None:
        chain = InputChain.from_calibration(faults.calibration(), wheel, steps=ChainSteps.none())
    else:
        chain = how.believed.chain(wheel)
    c = chain.to_contact(sensor)
    fy, mz = c["fy"], c["mz"]
    if how.residual is not None:
        fy, mz = how.residual.subtract(fy, mz)
    a = contact_half_length_at_load(c["fz"], pressure, wear, how.law).a * how.a_scale
    est = estimate(fy, c["fz"], mz, a, estimator)
    return np.asarray(mu_act - est.mu), est.status


def _studies(cfg: SensitivityConfig) -> list[Study]:
    base = _base(cfg, cfg.fz_n)
    law = matched_contact_law(cfg.preset, cfg.pressure, cfg.wear)
    deg = base.alpha / DEG
    none = SensorFaults()

    def curve(
        label: str, kind: Kind, faults: SensorFaults, how: Handling, b: _Base = base
    ) -> Curve:
        err, st = estimate_errors(b.truth, b.mu_act, cfg.wheel, faults, how, cfg.pressure, cfg.wear)
        return Curve(label, kind, deg, err, st)

    clean = curve("clean (no fault)", "clean", none, Handling(none, law))

    def ignored_and_known(
        cases: list[tuple[str, SensorFaults]], truth: _Base = base
    ) -> tuple[Curve, ...]:
        out = [
            curve(f"{lab}, ignored", "ignored", f, Handling(none, law), truth) for lab, f in cases
        ]
        lab0, f0 = cases[0]
        out.append(curve(f"{lab0}, compensated", "compensated", f0, Handling(f0, law), truth))
        return tuple(out)

    g, r, p = cfg.camber_deg, cfg.roll_deg, cfg.pitch_deg
    studies = [
        Study(
            "camber",
            "Camber (geometric)",
            "camber tilts the measuring axes: Fy reads sin(phi) Fz",
            (
                clean,
                *ignored_and_known(
                    [(f"γ = {s * g:+g}°", SensorFaults(camber_deg=s * g)) for s in (1, -1)]
                ),
            ),
        ),
        Study(
            "mounting",
            "Mounting angles",
            "roll mixes Fz into Fy, pitch mixes Mx into Mz",
            (
                clean,
                *ignored_and_known(
                    [
                        (f"roll {r:+g}°", SensorFaults(mounting=MountingAngles(roll_deg=r))),
                        (f"roll {-r:+g}°", SensorFaults(mounting=MountingAngles(roll_deg=-r))),
                        (f"pitch {p:+g}°", SensorFaults(mounting=MountingAngles(pitch_deg=p))),
                        (f"pitch {-p:+g}°", SensorFaults(mounting=MountingAngles(pitch_deg=-p))),
                    ]
                ),
            ),
        ),
        Study(
            "fy_offset",
            "Fy offset",
            "an untared lateral force offset",
            (
                clean,
                *ignored_and_known(
                    [
                        (
                            f"Fy0 = {s * cfg.fy_offset_n:+g} N",
                            SensorFaults(offsets=Offsets(fy_n=s * cfg.fy_offset_n)),
                        )
                        for s in (1, -1)
                    ]
                ),
            ),
        ),
        Study(
            "mz_offset",
            "Mz offset",
            "an untared aligning moment offset",
            (
                clean,
                *ignored_and_known(
                    [
                        (
                            f"Mz0 = {s * cfg.mz_offset_nm:+g} Nm",
                            SensorFaults(offsets=Offsets(mz_nm=s * cfg.mz_offset_nm)),
                        )
                        for s in (1, -1)
                    ]
                ),
            ),
        ),
    ]
    lever = SensorFaults(outboard_offset_m=cfg.lever_m)
    pushed = [
        replace(base, truth={**base.truth, "fx": s * cfg.fx_ratio * base.truth["fz"]})
        for s in (1, -1)
    ]
    lever_curves = [
        curve(
            f"d = {1e3 * cfg.lever_m:g} mm, Fx = {s * cfg.fx_ratio:+g} Fz, ignored",
            "ignored",
            lever,
            Handling(none, law),
            b,
        )
        for s, b in zip((1, -1), pushed, strict=True)
    ]
    lever_curves.append(
        curve(
            f"d = {1e3 * cfg.lever_m:g} mm, Fx = {cfg.fx_ratio:+g} Fz, compensated",
            "compensated",
            lever,
            Handling(lever, law),
            pushed[0],
        )
    )
    studies.append(
        Study(
            "lever",
            "Spin-axis lever",
            "the lever d puts d Fx into Mz (none at Fx = 0)",
            (clean, *lever_curves),
        )
    )
    e = cfg.a_rel_error
    studies.append(
        Study(
            "contact_length",
            "Contact length",
            "a wrong contact half-length",
            (
                clean,
                curve(f"a {100 * e:+g} %", "wrong", none, Handling(none, law, 1.0 + e)),
                curve(f"a {-100 * e:+g} %", "wrong", none, Handling(none, law, 1.0 - e)),
            ),
        )
    )
    load_curves: list[Curve] = [clean]
    for fz in cfg.loads_n:
        b = _base(cfg, fz)
        kn = f"{fz / 1e3:g} kN"
        load_curves += [
            curve(f"{kn}, Table 1 a (load ignored)", "ignored", none, Handling(none, FIXED), b),
            curve(
                f"{kn}, load law, default k_z", "wrong", none, Handling(none, ContactLoadModel()), b
            ),
            curve(f"{kn}, load law, matched k_z", "compensated", none, Handling(none, law), b),
        ]
    studies.append(
        Study(
            "load",
            "Load (contact length)",
            "the contact length at the actual load",
            tuple(load_curves),
        )
    )
    fy0, mz0 = cfg.residual_fy_n, cfg.residual_mz_nm
    res = [
        (
            f"Fy0 {s * fy0:+g} N, Mz0 {s * mz0:+g} Nm",
            SensorFaults(residual_fy_n=s * fy0, residual_mz_nm=s * mz0),
        )
        for s in (1, -1)
    ]
    res_curves = [curve(f"{lab}, ignored", "ignored", f, Handling(none, law)) for lab, f in res]
    res_curves.append(
        curve(
            f"{res[0][0]}, subtracted",
            "compensated",
            res[0][1],
            Handling(none, law, residual=ResidualOffsets(fy0, mz0, 1)),
        )
    )
    studies.append(
        Study(
            "residual",
            "Conicity and ply steer",
            "residual Fy and Mz at zero slip",
            (clean, *res_curves),
        )
    )
    return studies


# ---------------------------------------------------------------------------------------
# the combined case: the acceptance scenario

COMPONENTS: dict[str, tuple[str, ...]] = {
    "camber": ("camber_deg",),
    "mounting": ("mounting",),
    "offsets": ("offsets",),
    "lever": ("outboard_offset_m",),
    "residual": ("residual_fy_n", "residual_mz_nm"),
}


def acceptance_faults() -> dict[str, SensorFaults]:
    """The installation of the acceptance scenario's front wheels [O].

    Camber about -1 deg (ISO: top inward), offsets of tens of N and about a Nm, mounting
    tilts of a few tenths of a degree in roll and hundredths in pitch, a SWIFT-like 55 mm
    outboard offset and a 0.3 m loaded radius; no tyre residuals (the chain cannot know
    them, estimator.residual does).
    """
    return {
        "FR": SensorFaults(
            camber_deg=-1.0,
            mounting=MountingAngles(roll_deg=0.4, pitch_deg=-0.08, yaw_deg=0.1),
            offsets=Offsets(fx_n=15.0, fy_n=-40.0, fz_n=60.0, mx_nm=3.0, my_nm=-2.0, mz_nm=1.2),
            outboard_offset_m=0.055,
        ),
        "FL": SensorFaults(
            camber_deg=-1.2,
            mounting=MountingAngles(roll_deg=-0.3, pitch_deg=0.06, yaw_deg=-0.1),
            offsets=Offsets(fx_n=-10.0, fy_n=30.0, fz_n=-45.0, mx_nm=-2.0, my_nm=1.5, mz_nm=-0.9),
            outboard_offset_m=0.055,
        ),
    }


def acceptance_scenario(seed: int = 0) -> tuple[ScenarioResult, ScenarioConfig]:
    """The clockwise skid pad with :func:`acceptance_faults` (load transfer included)."""
    cfg = ScenarioConfig(faults=acceptance_faults(), sensors=six_channel_sensors(), seed=seed)
    return skid_pad(cfg), cfg


@dataclass(frozen=True)
class CombinedWheel:
    """The acceptance scenario on one wheel: chain on, chain off, and superposition."""

    wheel: str
    clean: Curve  # no fault, load law
    chain_on: Curve  # every fault, chain with the true calibration, load law
    chain_off: Curve  # every fault, pass-through, Table 1 contact length
    singles: tuple[Curve, ...]  # one fault at a time, otherwise as chain_off
    superposition: Curve  # clean + sum of (single - clean)

    def gap(self) -> float:
        """max |chain_off - superposition| where both are accepted on [2, 15] deg."""
        m = self.chain_off.accepted(2.0, 15.0) & self.superposition.accepted(2.0, 15.0)
        d = np.abs(self.chain_off.err - self.superposition.err)[m]
        return float(d.max()) if d.size else 0.0


def combined_wheel(
    truth: Mapping[str, FloatArray],
    wheel: str,
    faults: SensorFaults,
    law: ContactLoadModel,
    pressure: float,
    wear: str,
) -> CombinedWheel:
    """Chain on, chain off, one fault at a time and their sum, on one wheel's truth."""
    deg = np.abs(truth["slip_angle"]) / DEG

    def curve(label: str, kind: Kind, f: SensorFaults, how: Handling) -> Curve:
        err, st = estimate_errors(truth, truth["mu"], wheel, f, how, pressure, wear)
        return Curve(label, kind, deg, err, st)

    neutral = SensorFaults(radius=faults.radius)
    clean = curve("clean (no fault)", "clean", neutral, Handling(neutral, law))
    on = curve("all faults, chain compensates", "compensated", faults, Handling(faults, law))
    off = curve("all faults, chain off", "ignored", faults, Handling(None, FIXED))
    singles = []
    for name in COMPONENTS:
        only = faults.without(*(k for n, ks in COMPONENTS.items() if n != name for k in ks))
        if only != neutral:
            singles.append(curve(f"{name} only, chain off", "ignored", only, Handling(None, law)))
    singles.append(curve("load only, Table 1 a", "ignored", neutral, Handling(None, FIXED)))
    err = clean.err + np.sum([s.err - clean.err for s in singles], axis=0)
    accepted = np.all([np.isin(c.status, [int(s) for s in ACCEPTED]) for c in (clean, *singles)], 0)
    status = np.where(accepted, Status.VALID, Status.LOW_EXCITATION).astype(np.uint8)
    sup = Curve("sum of single-fault errors", "ignored", deg, err, status)
    return CombinedWheel(wheel, clean, on, off, tuple(singles), sup)


def combined_case(result: ScenarioResult, cfg: ScenarioConfig) -> list[CombinedWheel]:
    """:func:`combined_wheel` on every faulty wheel of a scenario run (base rate, no noise)."""
    law = matched_contact_law(cfg.preset, cfg.pressure, str(cfg.wear))
    return [
        combined_wheel(result.truth[w], w, f, law, cfg.pressure, str(cfg.wear))
        for w, f in cfg.faults.items()
    ]


# ---------------------------------------------------------------------------------------
# report


@dataclass(frozen=True)
class SensitivityReport:
    """Every study, the combined case and the checks for summary.json."""

    config: SensitivityConfig
    studies: tuple[Study, ...]
    combined: tuple[CombinedWheel, ...]
    checks: tuple[Check, ...] = field(default_factory=tuple)


def run_sensitivity(cfg: SensitivityConfig | None = None, seed: int = 0) -> SensitivityReport:
    """The single-parameter studies and the combined acceptance scenario."""
    c = cfg or SensitivityConfig()
    studies = tuple(_studies(c))
    result, scfg = acceptance_scenario(seed)
    combined = tuple(combined_case(result, scfg))
    clean = studies[0].curves[0]
    checks = [clean.check("clean", "the faithful tyre without faults", c.preset)]
    for st in studies:
        checks += [cv.check(st.key, st.finding, c.preset) for cv in st.curves if cv.kind != "clean"]
    pre = f"{scfg.preset} skid pad"
    for cw in combined:
        for cv in (cw.chain_on, cw.chain_off, cw.superposition):
            checks.append(cv.check(f"combined {cw.wheel}", "acceptance scenario", pre))
        checks.append(
            Check(
                f"combined {cw.wheel}: superposition gap",
                "errors do not simply add: max |chain off - sum of single-fault errors| "
                "where both are accepted on [2, 15] deg",
                cw.gap(),
                "reported (> 0 means the faults interact)",
                True,
                pre,
            )
        )
    return SensitivityReport(c, studies, combined, tuple(checks))


def summary(report: SensitivityReport) -> dict[str, Any]:
    """JSON-ready summary in the assessment's check format (sim.assessment.Check)."""
    must = [c for c in report.checks if "[clean]" in c.finding or "[compensated]" in c.finding]
    return {
        "config": {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(report.config).items()
        },
        "tolerance": BOUND,
        "checks": [c.as_dict() for c in report.checks],
        "compensated_pass": all(c.passed for c in must),
        "note": "checks of ignored or wrong handling fail where the parameter matters; the "
        "clean and compensated ones must pass",
    }
