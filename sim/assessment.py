"""The paper's assessment: TreadSim forces fed to the brush estimator (docs/model.md 2.11, 3.1,
3.2).

    mu_act(alpha) = mu0 / (1 + a_mu V_c sin|alpha|)      reference friction (docs/model.md 2.11)
    mu_err        = mu_act - mu_est                       (paper eq 6; > 0: under-estimation)

The estimator gets the model's Fy and Mz unchanged: x_pa = -Mz/(a Fy) and |Fy| are the same
in the model's Pacejka frame and in ISO (docs/model.md 0), and a from Table 1 through
``estimator.contact``. Checks P1-P10 (docs/model.md 3.2) run on the assessed preset; I3-I9
(docs/model.md 3.1) on the configurations docs/model.md 3.1 names, derived from the ``faithful``
preset; I10 on both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiremu.estimator import EstimatorConfig, brush_forces, estimate
from tiremu.estimator.contact import contact_half_length
from tiremu.estimator.corrected import estimate_skewed
from tiremu.sim.derived import Characteristics, characteristics, load_moments
from tiremu.sim.model import solve
from tiremu.sim.options import TireParams
from tiremu.sim.presets import Preset, load_preset
from tiremu.sim.pressure import PressureShape
from tiremu.sim.sweep import Case, Sweep, cases_of, run_sweep

FloatArray = NDArray[np.float64]
PRESSURES = (2.0, 2.4, 2.8)
WEARS = ("new", "worn")
DEG = np.pi / 180.0


def fig10_alpha() -> FloatArray:
    """The Fig 10 grid: 0 to 15 deg in 0.05 deg steps [rad]."""
    return np.round(np.arange(0.0, 15.0 + 1e-9, 0.05), 10) * DEG


def mu_actual(alpha: FloatArray, mu0: FloatArray, a_mu: float, v_c: FloatArray) -> FloatArray:
    """Reference friction mu0 / (1 + a_mu V_c sin|alpha|) (docs/model.md 2.11)."""
    return np.asarray(mu0 / (1.0 + a_mu * v_c * np.sin(np.abs(alpha))))


def estimator_half_length(preset: Preset, case: Case) -> float:
    """The estimator's contact half-length: Table 1 through estimator.contact (docs/model.md
    2.10)."""
    wear = case.wear if isinstance(case.wear, str) else 1e3 * preset.tread.depth(case.wear_fraction)
    return float(contact_half_length(case.pressure, wear, extrapolate=True))


@dataclass(frozen=True)
class Evaluation:
    """Estimates on a sweep; arrays of shape (cases, alpha)."""

    sweep: Sweep
    trail_form: str
    a_est: FloatArray  # (cases, 1) m
    mu_act: FloatArray
    mu_est: FloatArray
    err: FloatArray  # mu_act - mu_est (paper eq 6)
    mu_corrected: FloatArray  # pressure-corrected estimator (docs/model.md 1.7)
    err_corrected: FloatArray


def evaluate(sweep: Sweep, trail_form: str | None = None) -> Evaluation:
    """Run the brush estimator and the corrected one on every point of a sweep."""
    form = trail_form or sweep.preset.trail_form
    cfg = EstimatorConfig(trail_form=form)  # type: ignore[arg-type]
    s = sweep.state
    fz, eps = sweep.column("fz"), sweep.column("epsilon")
    a_est = np.array([[estimator_half_length(sweep.preset, c)] for c in sweep.cases])
    mu_act = mu_actual(
        sweep.alpha[None, :], sweep.column("mu0"), sweep.options.a_mu, sweep.column("v_c")
    )
    mu_est = estimate(s.fy, fz, s.mz, a_est, cfg).mu
    signed = EstimatorConfig(trail_form="sign-aware")  # the correction needs the Mz sign
    mu_cor = np.vstack(
        [
            estimate_skewed(s.fy[i], fz[i, 0], s.mz[i], a_est[i, 0], float(eps[i, 0]), signed).mu
            for i in range(len(sweep.cases))
        ]
    )
    return Evaluation(sweep, form, a_est, mu_act, mu_est, mu_act - mu_est, mu_cor, mu_act - mu_cor)


@dataclass(frozen=True)
class Check:
    """One check of docs/model.md 3: what it tests, what was measured, the bound and the verdict."""

    name: str
    finding: str
    measured: float | list[float]
    bound: str
    passed: bool
    preset: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "finding": self.finding,
            "preset": self.preset,
            "measured": self.measured,
            "bound": self.bound,
            "pass": bool(self.passed),
        }


def _in(alpha: FloatArray, lo: float, hi: float) -> NDArray[np.bool_]:
    """alpha [rad] within [lo, hi] deg (inclusive, to grid round-off)."""
    d = alpha / DEG
    return (d >= lo - 1e-9) & (d <= hi + 1e-9)


def _rows(ev: Evaluation, wear: str) -> list[int]:
    """Case rows of one wear, by ascending pressure."""
    idx = [i for i, c in enumerate(ev.sweep.cases) if c.wear == wear]
    return sorted(idx, key=lambda i: ev.sweep.cases[i].pressure)


def paper_checks(ev: Evaluation) -> list[Check]:
    """P1-P10 of docs/model.md 3.2 on an evaluation with the 6 Table 1 cases on the Fig 10 grid."""
    al, err, name = ev.sweep.alpha, ev.err, ev.sweep.preset.name
    aerr = np.abs(err)
    s, fz = ev.sweep.state, ev.sweep.column("fz")
    ch = characteristics(al, s.fy, s.mz, fz[:, 0])
    out: list[Check] = []

    def add(n: str, finding: str, measured: float | list[float], bound: str, ok: bool) -> None:
        m = [float(v) for v in measured] if isinstance(measured, list) else float(measured)
        out.append(Check(n, finding, m, bound, bool(ok), name))

    m1 = float(err[:, _in(al, 0.25, 1.5)].min())
    add("P1", "under-estimation at small slip", m1, "min mu_err on [0.25, 1.5] deg > 0", m1 > 0)
    ratio = aerr[:, _in(al, 0.25, 1.0)].max(1) / aerr[:, _in(al, 2.0, 15.0)].max(1)
    add(
        "P2",
        "error largest at small slip",
        float(ratio.min()),
        "min over cases >= 3",
        ratio.min() >= 3,
    )
    e2, e3 = float(aerr[:, _in(al, 2, 15)].max()), float(aerr[:, _in(al, 3, 15)].max())
    add(
        "P3",
        "stable from about 2 deg",
        [e2, e3],
        "<= 0.10 on [2, 15]; <= 0.05 on [3, 15] deg",
        e2 <= 0.10 and e3 <= 0.05,
    )
    big = err[:, _in(al, 10, 15)]
    lo4, hi4 = float(big.min()), float(big.max())
    add(
        "P4",
        "slight over-estimation above 10 deg",
        [lo4, hi4],
        "-0.05 <= mu_err < 0 on [10, 15] deg",
        lo4 >= -0.05 and hi4 < 0,
    )
    m5 = min(
        float(np.min(np.diff(aerr[_rows(ev, w)][:, np.isclose(al / DEG, a)], axis=0)))
        for w in WEARS
        for a in (0.25, 0.5)
    )
    add(
        "P5",
        "small slip: lower pressure estimates better",
        m5,
        "min |err| step with rising P at 0.25, 0.5 deg > 0",
        m5 > 0,
    )
    m6 = min(float(np.min(-np.diff(aerr[_rows(ev, w)][:, _in(al, 10, 15)], axis=0))) for w in WEARS)
    add(
        "P6",
        "large slip: higher pressure estimates better",
        m6,
        "min |err| step with falling P on [10, 15] deg > 0",
        m6 > 0,
    )
    add_p7(ev, ch, add)
    add_p8(ev, ch, add)
    over = aerr > 0.1
    amax = float(np.max(np.where(over, al[None, :], 0.0)) / DEG)
    add(
        "P9",
        "|mu_err| > 0.1 only at small slip",
        amax,
        "largest alpha with |err| > 0.1 < 2 deg",
        amax < 2.0,
    )
    spread_small = float(np.ptp(err[:, np.isclose(al / DEG, 0.5)]))
    spread_big = float(np.ptp(err[:, _in(al, 10, 15)], axis=0).max())
    r10 = spread_small / spread_big
    add(
        "P10",
        "pressure and wear matter at small slip only",
        r10,
        "spread at 0.5 deg / spread on [10, 15] >= 5",
        r10 >= 5,
    )
    return out


def add_p7(ev: Evaluation, ch: Characteristics, add: Callable[..., None]) -> None:
    """P7: the worn tyre is stiffer in partial sliding and grips less in full sliding."""
    al, s = ev.sweep.alpha, ev.sweep.state
    ratio = s.fy / ev.sweep.column("fz")
    i10 = int(np.argmin(np.abs(al / DEG - 10.0)))
    margins = []
    for p in PRESSURES:
        n, w = ev.sweep.index(p, "new"), ev.sweep.index(p, "worn")
        margins.append(
            [
                (ch.c_f_alpha[w] - ch.c_f_alpha[n]) / 1e3,
                ch.peak_fy_fz[n] - ch.peak_fy_fz[w],
                ratio[n, i10] - ratio[w, i10],
                float(np.min((ratio[w] - ratio[n])[(al > 0) & _in(al, 0, 1)])),
                float(np.min((ratio[n] - ratio[w])[_in(al, 8, 15)])),
            ]
        )
    m = np.min(np.array(margins), axis=0).tolist()
    add(
        "P7",
        "worn: stiffer in partial sliding, less grip in full sliding",
        m,
        "all > 0: C worn-new [kN/rad], peak Fy/Fz new-worn, Fy/Fz(10 deg) new-worn, "
        "worn-new on (0, 1] deg, new-worn on [8, 15] deg",
        min(m) > 0,
    )


def add_p8(ev: Evaluation, ch: Characteristics, add: Callable[..., None]) -> None:
    """P8: C_Falpha, C_Malpha and peak |Mz| fall with pressure; full sliding is P-independent."""
    al, s = ev.sweep.alpha, ev.sweep.state
    ratio = s.fy / ev.sweep.column("fz")
    fall_c, fall_m, fall_pk, same10, spread_pk = [], [], [], [], []
    for w in WEARS:
        r = _rows(ev, w)
        fall_c.append(float(np.min(-np.diff(ch.c_f_alpha[r]))) / 1e3)
        fall_m.append(float(np.min(-np.diff(ch.c_m_alpha[r]))))
        fall_pk.append(float(np.min(-np.diff(ch.peak_mz[r]))))
        same10.append(float(np.ptp(ratio[r][:, _in(al, 10, 15)], axis=0).max()))
        spread_pk.append(float(np.ptp(ch.peak_fy_fz[r])))
    m = [min(fall_c), min(fall_m), min(fall_pk), max(same10), max(spread_pk)]
    ok = m[0] > 0 and m[1] > 0 and m[2] > 0 and m[3] <= 1e-3 and m[4] < 0.02
    add(
        "P8",
        "pressure changes Fy and Mz; full-sliding force independent of P",
        m,
        "C_Fa step [kN/rad] > 0, C_Ma step [Nm/rad] > 0, peak |Mz| step [Nm] > 0 (falling P-wise); "
        "Fy/Fz spread over P on [10, 15] deg <= 1e-3; peak Fy/Fz spread < 0.02",
        ok,
    )


def _rigid_brush_errors(tire: TireParams, alpha: FloatArray, n: int) -> float:
    """Max of |dFy|/(mu Fz) and |dMz|/(mu Fz a) of rigid TreadSim versus the brush (docs/model.md
    1.1)."""
    opt = load_preset("faithful").options.with_(n=n, a_mu=0.0)
    s = solve(alpha, tire, opt)
    mu, fz, a, cp = (float(np.asarray(getattr(tire, k))) for k in ("mu0", "fz", "a", "c_p"))
    ref = brush_forces(-alpha, mu, fz, a, cp)  # ISO alpha = -alpha_Pacejka, same Fy and Mz
    return float(
        max(
            np.max(np.abs(s.fy - ref.fy)) / (mu * fz), np.max(np.abs(s.mz - ref.mz)) / (mu * fz * a)
        )
    )


def implementation_checks(i10_sweeps: list[Sweep]) -> list[Check]:
    """I3-I10 of docs/model.md 3.1 (I3-I9 on the faithful preset's new 2.4 bar tyre unless
    stated)."""
    fp = load_preset("faithful")
    base = fp.tire(2.4, "new")
    rigid = base.with_(kcl=np.inf, kct=np.inf, c_bend=np.inf)
    out: list[Check] = []

    def add(
        n: str,
        finding: str,
        measured: float | list[float],
        bound: str,
        ok: bool,
        pre: str = "faithful",
    ) -> None:
        m = [float(v) for v in measured] if isinstance(measured, list) else float(measured)
        out.append(Check(n, finding, m, bound, bool(ok), pre))

    al3 = np.array([0.5, 1, 2, 4, 6, 8]) * DEG
    errs = [_rigid_brush_errors(rigid, al3, n) for n in (50, 100, 200, 400)]
    per_doubling = (errs[0] / errs[3]) ** (1.0 / 3.0)
    add(
        "I3",
        "rigid TreadSim reproduces the analytic brush",
        [errs[1], per_doubling],
        "error (scaled by mu Fz, mu Fz a) at n = 100 <= 1e-3; "
        "mean reduction per doubling 50 -> 400 >= 3",
        errs[1] <= 1e-3 and per_doubling >= 3.0,
    )
    al = np.array([0.5, 1, 2, 4, 8, 12]) * DEG
    s_inf = solve(al, base.with_(kcl=np.inf), fp.options)
    s_kcl = solve(al, base.with_(kcl=128850.0), fp.options)
    d4 = float(
        max(np.max(np.abs(s_kcl.fy / s_inf.fy - 1)), np.max(np.abs(s_kcl.mz / s_inf.mz - 1)))
    )
    add("I4", "KCL has no effect in pure side slip", d4, "relative change <= 1e-9", d4 <= 1e-9)
    a0 = 0.05 * DEG
    c0 = 2.0 * float(np.asarray(base.c_p)) * float(np.asarray(base.a)) ** 2
    kct = float(np.asarray(base.kct))
    c_model = float(solve(a0, base, fp.options).fy / a0)
    c_ref = c0 / (1.0 + c0 * float(np.asarray(base.a)) / (3.0 * kct))
    d5 = abs(c_model / c_ref - 1.0)
    add(
        "I5",
        "yaw compliance lowers C_Falpha as C0/(1 + C0 a/(3 KCT))",
        d5,
        "relative <= 0.01",
        d5 <= 0.01,
    )
    x6 = float(solve(0.1 * DEG, base.with_(c_bend=4000.0), fp.options).x_pa)
    add("I6", "belt bending raises the trail above a/3", x6, "x_pa(0.1 deg) > 1/3", x6 > 1.0 / 3.0)
    al7 = np.array([10.0, 12.0, 15.0]) * DEG
    s7 = solve(al7, base, fp.options)
    ref7 = mu_actual(al7, np.asarray(base.mu0), fp.options.a_mu, np.asarray(base.v_c))
    d7 = float(np.max(np.abs(s7.fy / float(np.asarray(base.fz)) - ref7)))
    add("I7", "full sliding follows mu0/(1 + a_mu V_c sin alpha)", d7, "<= 2e-3", d7 <= 2e-3)
    shape = PressureShape("skewed")
    eps = 0.05 * (2.4 / 2.0) ** 2
    total, xc = load_moments(shape, eps, a=0.06)
    d8 = [abs(total - 1.0), abs(xc / (eps * 0.06 / 5.0) - 1.0)]
    add(
        "I8",
        "skewed parabola: integral Fz, centroid eps a / 5",
        d8,
        "both relative <= 1e-6",
        max(d8) <= 1e-6,
    )
    add_i9(fp, add)
    for sw in i10_sweeps:
        it, res = sw.state.iterations, sw.state.residual
        worst = [float(it.max()), float(np.nanmax(res))]
        add(
            "I10",
            "carcass iteration converges on all Table 1 cases",
            worst,
            "iterations <= 30 and relative residual < 1e-9",
            worst[0] <= 30 and worst[1] < 1e-9,
            sw.preset.name,
        )
    return out


def add_i9(fp: Preset, add: Callable[..., None]) -> None:
    """I9: config F at n = 400, sign-aware: mu_est vs mu(|V_b|) and lambda_est vs lambda_TS."""
    al = np.round(np.arange(0.5, 6.0 + 1e-9, 0.05), 10) * DEG
    sw = run_sweep(fp, cases_of(PRESSURES, WEARS), al, options=fp.options.with_(n=400))
    s = sw.state
    a_est = np.array([[estimator_half_length(fp, c)] for c in sw.cases])
    est = estimate(s.fy, sw.column("fz"), s.mz, a_est, EstimatorConfig(trail_form="sign-aware"))
    m = [float(np.max(np.abs(est.mu - s.mu_b))), float(np.max(np.abs(est.lam - s.lam)))]
    add(
        "I9",
        "config F: the estimator recovers mu(|V_b|) and lambda_TS",
        m,
        "|mu_est - mu(V_b)| <= 0.002 and |lambda_est - lambda_TS| <= 0.005 on [0.5, 6] deg",
        m[0] <= 0.002 and m[1] <= 0.005,
    )


@dataclass(frozen=True)
class Assessment:
    """Everything the assess command reports for one preset."""

    evaluation: Evaluation
    characteristics: Characteristics
    checks: list[Check] = field(default_factory=list)


def assess(preset: Preset, alpha: FloatArray | None = None) -> Assessment:
    """Sweep the 6 Table 1 cases on the Fig 10 grid, estimate, and run every check."""
    al = fig10_alpha() if alpha is None else alpha
    sweep = run_sweep(preset, cases_of(PRESSURES, WEARS), al)
    ev = evaluate(sweep)
    i10 = [sweep]
    if preset.name != "faithful":
        i10.append(run_sweep(load_preset("faithful"), cases_of(PRESSURES, WEARS), al))
    checks = paper_checks(ev) + implementation_checks(i10)
    ch = characteristics(al, sweep.state.fy, sweep.state.mz, sweep.column("fz")[:, 0])
    return Assessment(ev, ch, checks)


def corrected_summary(ev: Evaluation) -> dict[str, Any]:
    """Max |mu_err| of the plain and the pressure-corrected estimator by slip range and case."""
    al = ev.sweep.alpha
    ranges = {"0.25-1": (0.25, 1.0), "1-2": (1.0, 2.0), "2-15": (2.0, 15.0), "10-15": (10.0, 15.0)}
    out: dict[str, Any] = {}
    for i, c in enumerate(ev.sweep.cases):
        out[c.label] = {
            name: {
                "plain": float(np.nanmax(np.abs(ev.err[i, _in(al, lo, hi)]))),
                "corrected": float(np.nanmax(np.abs(ev.err_corrected[i, _in(al, lo, hi)]))),
            }
            for name, (lo, hi) in ranges.items()
        }
    return out


def summary(assessment: Assessment) -> dict[str, Any]:
    """JSON-ready summary: one entry per check, plus the corrected estimator's errors."""
    ev = assessment.evaluation
    ch = assessment.characteristics
    return {
        "preset": ev.sweep.preset.name,
        "trail_form": ev.trail_form,
        "checks": [c.as_dict() for c in assessment.checks],
        "all_pass": all(c.passed for c in assessment.checks),
        "cases": [
            {
                "case": c.label,
                "a_model_m": float(np.asarray(ev.sweep.tires[i].a)),
                "a_estimator_m": float(ev.a_est[i, 0]),
                "C_Falpha_kN_per_rad": float(ch.c_f_alpha[i] / 1e3),
                "C_Malpha_Nm_per_rad": float(ch.c_m_alpha[i]),
                "t0_mm": float(ch.t0[i] * 1e3),
                "peak_Fy_over_Fz": float(ch.peak_fy_fz[i]),
                "peak_abs_Mz_Nm": float(ch.peak_mz[i]),
            }
            for i, c in enumerate(ev.sweep.cases)
        ],
        "corrected_estimator_max_abs_err": corrected_summary(ev),
    }
