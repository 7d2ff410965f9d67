"""Checks E1-E6 of the operating envelope on the runs of sim.envelope (docs/envelope.md).

Each check is a ``sim.assessment.Check``: what it tests, what was measured, the bound and
the verdict. The bounds are the report's definitions, never tuned to the result. Tables
(``point_rows``) carry every grid point's coverage and error for the figures and the
side-by-side comparison of the configurations.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from tiremu.dbc.quality import Gate
from tiremu.sim.assessment import Check
from tiremu.sim.envelope import CONFIGS, STEP_T, Grid, Run, finite, p99
from tiremu.sim.envelope_drives import Offsets
from tiremu.sim.envelope_run import configured, reference
from tiremu.sim.sensors import NOISE_TYPES

LAM_BAND = (0.3, 0.75)  # the simulator's lambda band of check E1
FX_REL_DEFAULT = 0.3  # the relative Fx gate's default where the config has none
NOISE_LEVELS = Grid().noise_levels  # check E4
INDEPENDENT_S = 0.1  # s between calibration samples: beyond the 10 Hz filter's memory
DETECT_S = 1.0  # s, the plausibility detection time (check E5)
TRACK_S, TRACK_TOL = 0.3, 0.05  # check E6


def e2_bound(preset: str, mu: float) -> float:
    """Check E2's bound on |mu_actual - mu_estimate| at surface level mu."""
    return max(0.03, 0.10 * mu) if preset == "paper" else max(0.02, 0.05 * mu)


def _select(runs: Iterable[Run], **want: Any) -> list[Run]:
    """Runs (or their points) with every attribute given."""
    out = []
    for r in runs:
        if all(getattr(r, k, getattr(r.point, k, None)) == v for k, v in want.items()):
            out.append(r)
    return out


def _alpha_min(config: str) -> float:
    return float(configured(CONFIGS[config])[0].gates.alpha_min_deg)


def band_coverage(r: Run, alpha_min: float) -> tuple[float, float, float, int]:
    """VALID share in the lambda band, VALID share above the alpha floor, the share the
    floor removes, and the band's tick count."""
    band = (r.lam >= LAM_BAND[0]) & (r.lam <= LAM_BAND[1])
    elig = band & (np.abs(r.alpha_deg) >= alpha_min + 0.1)
    v = r.ticks.valid
    n = int(band.sum())

    def share(m: np.ndarray) -> float:
        return float(v[m].mean()) if m.any() else math.nan

    removed = float((band & ~elig).sum() / n) if n else math.nan
    return share(band), share(elig), removed, n


def point_rows(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """One row per grid or variant run: coverage and error statistics."""
    rows = []
    for r in runs:
        if r.family not in ("grid", "variant", "low_mu", "wear_unconfigured"):
            continue
        p = r.point
        cov, cov_e, removed, n = band_coverage(r, _alpha_min(r.config))
        v = r.ticks.valid
        e = r.err[v]
        rows.append(
            {
                "family": r.family,
                "label": r.label,
                "preset": p.preset,
                "config": r.config,
                "noise": r.noise,
                "mu": p.mu,
                "fx_fz": p.fx_ratio,
                "fz_n": p.fz,
                "speed": p.speed,
                "pressure": p.pressure,
                "wear": p.wear,
                "band_ticks": n,
                "coverage_band": cov,
                "coverage_eligible": cov_e,
                "floor_removed": removed,
                "valid_ticks": int(v.sum()),
                "p99_abs_err": p99(e),
                "max_abs_err": float(np.max(np.abs(finite(e)))) if finite(e).size else math.nan,
                "mean_err": float(np.mean(finite(e))) if finite(e).size else math.nan,
                "bound": e2_bound(p.preset, p.mu),
            }
        )
    return rows


def _row(rows: list[dict[str, Any]], **want: Any) -> list[dict[str, Any]]:
    return [r for r in rows if all(r[k] == v for k, v in want.items())]


def _worst(values: list[tuple[float, str]]) -> tuple[float, str]:
    ok = [v for v in values if math.isfinite(v[0])]
    return max(ok) if ok else (math.nan, "none")


def compare_config(rows: list[dict[str, Any]], config: str) -> dict[str, Any]:
    """E1's lowest coverage and E2's worst p99 ratio (grid, Fx = 0, noise x1) under
    ``config`` next to the shipped defaults, per preset."""
    out: dict[str, Any] = {}
    for preset in ("faithful", "paper"):
        for cfg in ("new", config):
            sel = _row(rows, family="grid", preset=preset, config=cfg, noise=1.0, fx_fz=0.0)
            worst = _worst([(r["p99_abs_err"] / r["bound"], r["label"]) for r in sel])
            cov = min(((r["coverage_eligible"], r["label"]) for r in sel), default=(math.nan, ""))
            out[f"{preset} {cfg}"] = {
                "worst_p99_over_bound": list(worst),
                "lowest_coverage": list(cov),
            }
    return out


def check_e1(rows: list[dict[str, Any]]) -> tuple[Check, dict[str, Any]]:
    """E1: faithful, pure side slip, noise x1: >= 80 % VALID of the eligible band ticks."""
    sel = _row(rows, family="grid", preset="faithful", config="new", noise=1.0, fx_fz=0.0)
    cov = [(r["coverage_eligible"], f"mu={r['mu']:g} Fz={r['fz_n']:g}") for r in sel]
    lo = min(cov, default=(math.nan, "none"))
    removed = max((r["floor_removed"] for r in sel), default=math.nan)
    info = {
        f"{pre} {cfg}": {
            f"mu={r['mu']:g} Fz={r['fz_n']:g}": [r["coverage_eligible"], r["coverage_band"]]
            for r in _row(rows, family="grid", preset=pre, config=cfg, noise=1.0, fx_fz=0.0)
        }
        for pre in ("faithful", "paper")
        for cfg in ("new", "old")
    }
    ok = bool(sel) and all(c >= 0.8 for c, _ in cov)
    chk = Check(
        "E1 coverage",
        f"lowest VALID share {lo[0]:.3f} at {lo[1]}; the alpha_min floor removes up to "
        f"{removed:.3f} of the band ticks (paper preset and old behaviour in comparison)",
        [lo[0], removed],
        "VALID share of ticks with 0.3 <= lambda <= 0.75 and |alpha| >= alpha_min + 0.1 deg "
        ">= 0.80 for every mu and load (faithful, Fx = 0, noise x1)",
        ok,
        "faithful",
    )
    return chk, info


def _accuracy(
    runs: Sequence[Run], preset: str, families: tuple[str, ...], fx0: bool
) -> dict[str, Any]:
    """Per point: p99 |err| of VALID ticks at noise x1 and max |err| noise-free, over E2's bound."""
    out: dict[str, Any] = {"p99": [], "clean": [], "empty": [], "fx_rel": 0}
    cfg, _ = configured(CONFIGS["new"])
    fx_rel = float(getattr(cfg.gates, "fx_rel", FX_REL_DEFAULT))
    fx_max = float(cfg.gates.fx_max)
    sel = [r for r in runs if r.family in families and r.point.preset == preset]
    sel = [r for r in sel if (r.point.fx_ratio == 0.0) == fx0]
    noisy = [r for r in sel if r.config == "new" and r.noise == 1.0]
    clean_cfg = "new" if fx0 else "open"  # under Fx the noise-free twin runs without fx_max
    clean = {r.label: r for r in sel if r.config == clean_cfg and r.noise == 0.0}
    for r in noisy:
        b = e2_bound(preset, r.point.mu)
        v = r.ticks.valid
        if not v.any():
            out["empty"].append(r.label)
            continue
        out["p99"].append((p99(r.err[v]) / b, r.label))
        # |Fx| > fx_rel mu_hat Fz on a VALID tick: the relative gate let it through
        out["fx_rel"] += int(np.sum(np.abs(r.fx_fz[v]) > fx_rel * r.ticks.mu[v] + 1e-3))
        c = clean.get(r.label)
        if c is not None:
            cv = c.ticks.valid & (np.abs(c.fx_fz) <= fx_max)
            if cv.any():
                out["clean"].append((float(np.max(np.abs(finite(c.err[cv])))) / b, r.label))
    return out


def check_e2(runs: Sequence[Run]) -> list[Check]:
    """E2: per point at noise x1, p99 |error| within the bound; noise-free VALID ticks too."""
    out = []
    for preset, text in (("faithful", "max(0.02, 0.05 mu)"), ("paper", "max(0.03, 0.10 mu)")):
        a = _accuracy(runs, preset, ("grid", "variant"), fx0=True)
        w1, w2 = _worst(a["p99"]), _worst(a["clean"])
        ok = bool(a["p99"]) and w1[0] <= 1.0 and (math.isnan(w2[0]) or w2[0] <= 1.0)
        out.append(
            Check(
                f"E2 accuracy ({preset})",
                f"worst p99 |err| / bound {w1[0]:.3f} ({w1[1]}); worst noise-free |err| / bound "
                f"{w2[0]:.3f} ({w2[1]}); {len(a['empty'])} points without a VALID tick",
                [w1[0], w2[0]],
                f"p99 |mu_act - mu_est| <= {text} per point at noise x1 and every noise-free "
                "VALID tick within it (ratios <= 1; Fx = 0 grid and speed/pressure/wear sub-grid)",
                ok,
                preset,
            )
        )
    return out


def fx_max_from_envelope(runs: Sequence[Run]) -> dict[str, Any]:
    """The largest |Fx|/Fz level at which every noise-free VALID tick (fx_max gate open,
    faithful) meets E2's bound; with the uncorrected (old behaviour) p99 errors by level."""
    levels = sorted({abs(r.point.fx_ratio) for r in runs if r.family == "grid"})
    served, ok_so_far = 0.0, True
    corrected: dict[str, float] = {}
    uncorrected: dict[str, float] = {}
    for lvl in levels:
        sel = [r for r in runs if r.family == "grid" and r.point.preset == "faithful"]
        sel = [r for r in sel if abs(r.point.fx_ratio) == lvl]
        opened = [r for r in sel if r.config == ("new" if lvl == 0 else "open") and r.noise == 0]
        worst = 0.0
        for r in opened:
            v = r.ticks.valid
            if v.any():
                worst = max(
                    worst,
                    float(np.max(np.abs(finite(r.err[v])))) / e2_bound("faithful", r.point.mu),
                )
        corrected[f"{lvl:g}"] = worst
        old = [r for r in sel if r.config == "old" and r.noise == 1.0]
        errs = [p99(r.err[r.ticks.valid]) for r in old if r.ticks.valid.any()]
        uncorrected[f"{lvl:g}"] = max(errs) if errs else math.nan
        ok_so_far = ok_so_far and worst <= 1.0
        if ok_so_far:
            served = lvl
    return {
        "fx_max": served,
        "corrected_worst_err_over_bound": corrected,
        "uncorrected_p99_abs_err": uncorrected,
    }


def check_e3(runs: Sequence[Run]) -> tuple[Check, dict[str, Any]]:
    """E3: under Fx, every VALID tick meets E2 (the gates decide) and none exceeds fx_rel."""
    worst1, worst2, fx_rel, empty = [], [], 0, []
    for preset in ("faithful", "paper"):
        a = _accuracy(runs, preset, ("grid",), fx0=False)
        worst1 += a["p99"]
        worst2 += a["clean"]
        fx_rel += a["fx_rel"] + _accuracy(runs, preset, ("grid",), fx0=True)["fx_rel"]
        empty += a["empty"]
    w1, w2 = _worst(worst1), _worst(worst2)
    info = fx_max_from_envelope(runs) | {"excluded_points": empty}
    # no VALID tick under Fx at all is no evidence for the correction: it fails
    ok = bool(worst1) and w1[0] <= 1.0 and (math.isnan(w2[0]) or w2[0] <= 1.0) and fx_rel == 0
    fx_max = float(configured(CONFIGS["new"])[0].gates.fx_max)
    none = "" if worst1 else f"no VALID tick on the Fx grid under the shipped fx_max {fx_max:g}; "
    chk = Check(
        "E3 combined slip",
        f"{none}worst p99 |err| / E2 bound {w1[0]:.3f} ({w1[1]}); noise-free {w2[0]:.3f} "
        f"({w2[1]}); {fx_rel} VALID ticks beyond fx_rel; {len(empty)} points excluded by the "
        f"gates; fx_max from the envelope {info['fx_max']:g}",
        [w1[0], w2[0], float(fx_rel)],
        "every VALID tick of the Fx grid meets E2 (ratios <= 1) and no VALID tick has "
        "|Fx| > fx_rel mu_est Fz",
        ok,
    )
    return chk, info


def _calibration(runs: Sequence[Run], unquantised: bool) -> tuple[dict[str, Any], list[str]]:
    """Per calibration case (model, noise type and level, band): the noise-induced error's
    shares within 1 and 2 mu_std, on the decoded frames or on what the core computed before
    encoding (``unquantised``: unrounded mu and mu_std, no ties); and the combinations of
    the goal not run."""
    calib = [r for r in runs if r.family == "calib"]
    clean = {r.label: r for r in calib if r.noise == 0.0}
    table: dict[str, Any] = {}
    for r in (r for r in calib if r.noise > 0.0):
        c = clean.get(r.label)
        if c is None:
            continue
        mu, c_mu = (r.ticks.mu_raw, c.ticks.mu_raw) if unquantised else (r.ticks.mu, c.ticks.mu)
        std = r.ticks.mu_std_raw if unquantised else r.ticks.mu_std
        for s, (t0, t1) in _band_windows(r):
            t = r.ticks.t
            idx = np.flatnonzero((t >= t0) & (t <= t1) & r.ticks.valid & c.ticks.valid)
            if idx.size:
                idx = idx[:: max(round(INDEPENDENT_S / (t[1] - t[0])), 1)]
            d = mu[idx] - c_mu[idx]
            n = int(idx.size)
            s1 = within(d, std[idx], 1.0)
            s2 = within(d, std[idx], 2.0)
            table[f"{r.label} {r.kind} x{r.noise:g} s={s:g}"] = {
                "n": n,
                "within_1_sigma": s1,
                "within_2_sigma": s2,
                "median_mu_std": float(np.median(std[idx])) if n else math.nan,
                "rms_noise_err": float(np.sqrt(np.mean(d**2))) if n else math.nan,
                "in_goal": _in_goal(s1, s2),
            }
    done = {(r.kind, r.noise) for r in calib if r.noise > 0.0}
    missing = [f"{k} x{lvl:g}" for k in NOISE_TYPES for lvl in NOISE_LEVELS if (k, lvl) not in done]
    return table, missing


def _calibration_check(
    name: str, what: str, table: dict[str, Any], missing: list[str], resolution: bool
) -> Check:
    """The calibration goal over every case of ``table``; ``resolution``: mark the cases
    whose median sent mu_std is at most 2 frame steps (the round-up alone inflates it by up
    to one step)."""
    rows = list(table.values())
    f1 = finite(np.array([v["within_1_sigma"] for v in rows] or [math.nan]))
    f2 = finite(np.array([v["within_2_sigma"] for v in rows] or [math.nan]))
    counts = [v["n"] for v in rows]
    stats = [
        float(f2.min()) if f2.size else math.nan,
        float(f2.max()) if f2.size else math.nan,
        float(f1.min()) if f1.size else math.nan,
        float(f1.max()) if f1.size else math.nan,
        float(min(counts)) if counts else 0.0,
    ]
    ok = (
        not missing
        and bool(counts)
        and min(counts) >= 200
        and stats[0] >= 0.90
        and stats[1] <= 0.99
        and stats[2] >= 0.55
        and stats[3] <= 0.80
    )
    note = f"not run: {', '.join(missing)}; " if missing else ""
    models = sorted({k.split()[0] for k in table})
    step = mu_std_step()
    outside = [
        f"{k} ({v['within_1_sigma']:.2f}/{v['within_2_sigma']:.2f}"
        + (", at resolution" if resolution and v["median_mu_std"] <= 2 * step + 1e-9 else "")
        + ")"
        for k, v in table.items()
        if not v["in_goal"]
    ]
    return Check(
        name,
        f"{note}within 2 mu_std {stats[0]:.3f}-{stats[1]:.3f}, within 1 mu_std "
        f"{stats[2]:.3f}-{stats[3]:.3f}, at least {int(stats[4])} independent samples per "
        f"band ({', '.join(models)}; {len(table)} band x level x type cases); "
        f"{len(outside)} outside the goal (within 1/2 mu_std): {'; '.join(outside) or 'none'}",
        stats,
        f"{what}: per band, model, noise level (x0.5, x1, x2) and noise type (white, AR(1) "
        "5 Hz, Fy-Mz correlated 0.5, DBC-quantised): 90-99 % of noise-induced errors within "
        "2 mu_std and 55-80 % within 1 mu_std, >= 200 independent samples",
        ok,
    )


def check_e4(runs: Sequence[Run]) -> tuple[Check, dict[str, Any]]:
    """E4: noise-induced error within 1 and 2 mu_std at the calibration goal, per band,
    model, noise level and type, on the decoded frames; every combination must have run."""
    table, missing = _calibration(runs, unquantised=False)
    what = "decoded frames (mu step 0.001, MuStd step 0.002 rounded up, ties count half)"
    return _calibration_check("E4 calibration", what, table, missing, True), table


def check_c4(runs: Sequence[Run]) -> tuple[Check, dict[str, Any]]:
    """C4, reported next to E4: the same goal on what the core computed before encoding
    (unrounded mu and mu_std), the estimator's calibration without the frame's resolution."""
    table, missing = _calibration(runs, unquantised=True)
    what = "the core's unrounded mu and mu_std (before encoding)"
    name = "C4 calibration before encoding"
    return _calibration_check(name, what, table, missing, False), table


def _in_goal(s1: float, s2: float) -> bool:
    return 0.55 <= s1 <= 0.80 and 0.90 <= s2 <= 0.99


def mu_std_step() -> float:
    """The estimate frame's mu_std step (reference DBC)."""
    return float(reference().get_message_by_name("EST_FR").get_signal_by_name("MuStd").scale)


def within(d: np.ndarray, std: np.ndarray, k: float) -> float:
    """Share of |d| within k std, a tie counted half (NaN for no samples).

    The decoded d is a multiple of mu's step (0.001) and k std of mu_std's (0.002), so
    |d| = k std exactly is frequent; a tie is where the continuous error lies within half a
    step of the limit, as likely inside as outside it (docs/mu-std.md section 7)."""
    if not d.size:
        return math.nan
    gap = np.abs(d) - k * std
    tie = np.abs(gap) <= 1e-9
    return float(np.mean((gap < 0) & ~tie) + 0.5 * np.mean(tie))


def _band_windows(r: Run) -> list[tuple[float, tuple[float, float]]]:
    """Slip fraction and (start, end) [s] of each calibration hold, its first 0.5 s
    (settling) left out."""
    t, out = 0.0, []
    for seg in r.segments:
        if seg.alpha_start == seg.alpha_end != 0.0 and seg.duration > 1.0:
            s = round(abs(seg.alpha_start) / seg.curves.alpha_slide, 3)
            out.append((s, (t + 0.5, t + seg.duration)))
        t += seg.duration
    return out


def check_e5(runs: Sequence[Run]) -> tuple[list[Check], dict[str, Any]]:
    """E5: a single sign error never VALID or FULL_SLIDING after 1 s; no false gate 9."""
    info: dict[str, Any] = {"sign_errors": {}, "false_alarm_runs": []}
    bad_total = 0
    for r in _select(runs, family="sign"):
        t = r.ticks.t
        start = t[np.argmax(np.abs(r.alpha_deg) >= 0.5)]
        bad = int(np.sum(r.ticks.fresh & (t > start + DETECT_S)))
        bad_total += bad
        info["sign_errors"][r.label] = {
            "fresh_after_1s": bad,
            "gate9": bool(np.any(r.ticks.gate == 9)),
        }
    alarms = [r.label for r in runs if r.family != "sign" and np.any(r.ticks.gate == 9)]
    info["false_alarm_runs"] = alarms
    n_sign = len(info["sign_errors"])
    checked = [r for r in runs if r.family != "sign"]
    kinds = {
        "grid": "envelope drives",
        "variant": "speed/pressure/wear drives",
        "low_mu": "low-mu drives with offsets",
        "sine": "sine steers (with Mz0 +2 Nm and Fy0 -100 N where run)",
        "step": "friction steps",
        "calib": "calibration holds",
        "wear_unconfigured": "the worn tyre with the service configured for a new one",
        "scenario": "the demo's skid pad, the wet patch and the skid pad at camber +-2 deg",
    }
    ran = ", ".join(v for k, v in kinds.items() if any(r.family == k for r in checked))
    return [
        Check(
            "E5 plausibility (sign errors)",
            f"{bad_total} VALID/FULL_SLIDING ticks later than 1 s after the slip angle reached "
            f"0.5 deg, over {n_sign} single sign errors (Fy, Mz, slip angle); gate 9 reported in "
            f"{sum(v['gate9'] for v in info['sign_errors'].values())} of them",
            float(bad_total),
            "0 VALID or FULL_SLIDING ticks after 1 s",
            n_sign > 0 and bad_total == 0,
        ),
        Check(
            "E5 plausibility (no false alarm)",
            f"gate 9 on {len(alarms)} of {len(checked)} correct-sign runs ({ran})",
            float(len(alarms)),
            "gate 9 never reported on a correct-sign drive",
            not alarms,
        ),
    ], info


def check_e6(runs: Sequence[Run]) -> tuple[Check, dict[str, Any]]:
    """E6: after each friction step, a close VALID estimate within 0.3 s; no stray VALID."""
    info: dict[str, Any] = {}
    delays, stray = [], 0
    for r in _select(runs, family="step"):
        t, mu, v = r.ticks.t, r.ticks.mu, r.ticks.valid
        for k, ts in enumerate(STEP_T):
            end = STEP_T[k + 1] if k + 1 < len(STEP_T) else t[-1] + 1.0
            # each surface's friction at the held slip angle: its truth away from the step
            old = float(np.nanmedian(r.mu_act[(t > ts - 0.5) & (t < ts - 0.1)]))
            new = float(np.nanmedian(r.mu_act[(t > ts + 0.1) & (t < end)]))
            after = (t >= ts) & (t < end)
            close = after & v & (np.abs(mu - new) <= TRACK_TOL)
            delay = float(t[np.argmax(close)] - ts) if close.any() else math.inf
            old_ok = (np.abs(mu - old) <= TRACK_TOL) & (t - r.ticks.age < ts)
            bad = after & v & (np.abs(mu - new) > TRACK_TOL) & ~old_ok
            delays.append(delay)
            stray += int(bad.sum())
            info[f"step {old:.3f} -> {new:.3f} at {ts:g} s"] = {
                "first_close_valid_s": delay,
                "stray_valid_ticks": int(bad.sum()),
            }
    worst = max(delays, default=math.inf)
    return Check(
        "E6 tracking",
        f"first VALID estimate within 0.05 of the new mu after at most {worst:.2f} s; "
        f"{stray} VALID ticks after a step near neither surface",
        [worst, float(stray)],
        "first close VALID <= 0.3 s after each step; every later VALID tick within 0.05 of the "
        "new mu, or of the old one with an age reaching back before the step",
        worst <= TRACK_S and stray == 0,
        "faithful",
    ), info


def transient(runs: Sequence[Run]) -> dict[str, Any]:
    """Sine steer error at each frequency (reported, no bound)."""
    out = {}
    for r in _select(runs, family="sine"):
        if r.offsets != Offsets():
            continue
        v = r.ticks.valid
        e = finite(r.err[v])
        held = ~r.ticks.fresh & (np.abs(r.alpha_deg) >= 0.5)
        gates = np.bincount(r.ticks.gate[held], minlength=1)
        out[r.label] = {
            "valid_ticks": int(v.sum()),
            "excited_ticks": int((np.abs(r.alpha_deg) >= 0.5).sum()),
            "held_by_gate": {_gate_name(g): int(n) for g, n in enumerate(gates) if n},
            "p99_abs_err": p99(e),
            "rms_err": float(np.sqrt(np.mean(e**2))) if e.size else math.nan,
        }
    return out


def _gate_name(code: int) -> str:
    return Gate(code).name if code in Gate._value2member_map_ else str(code)


def low_mu(rows: list[dict[str, Any]]) -> tuple[Check, dict[str, Any]]:
    """The low-mu points under transducer, contact-length and lever errors, against E2."""
    sel = _row(rows, family="low_mu")
    served = []
    for mu in sorted({r["mu"] for r in sel}):
        rs = [r for r in sel if r["mu"] == mu]
        if all(r["valid_ticks"] > 0 and r["p99_abs_err"] <= r["bound"] for r in rs):
            served.append(mu)
    mus = sorted({r["mu"] for r in sel})
    # the lowest mu from which every tested mu is served
    lowest = next((m for m in mus if all(x in served for x in mus if x >= m)), math.nan)
    worst = _worst([(r["p99_abs_err"] / r["bound"], r["label"]) for r in sel if r["valid_ticks"]])
    empty = [r["label"] for r in sel if not r["valid_ticks"]]
    info = {
        "lowest_mu_served": lowest,
        "cases": {r["label"]: [r["p99_abs_err"], r["bound"], r["valid_ticks"]] for r in sel},
    }
    return Check(
        "R1 low mu under sensor errors",
        f"worst p99 |err| / E2 bound {worst[0]:.3f} ({worst[1]}); {len(empty)} cases without "
        f"a VALID tick; mu served under every error: {served or 'none'} (of {mus}); lowest mu "
        f"served {lowest:g}",
        [worst[0], float(len(empty)), lowest],
        "p99 within E2's bound for Mz0 +-1 Nm, Fy0 +-50 N, a +-2 %, d +-5 mm at Fx/Fz = fx_max, "
        "at each mu tested (the issue's mu <= 0.3, and 0.5)",
        bool(sel) and len(served) == len({r["mu"] for r in sel}),
        "faithful",
    ), info


def summary(runs: Sequence[Run], quick: bool) -> dict[str, Any]:
    """JSON-ready report: the checks, the configurations compared and every table."""
    rows = point_rows(runs)
    e1, coverage = check_e1(rows)
    e3, combined = check_e3(runs)
    e4, calibration = check_e4(runs)
    c4, calibration_unquantised = check_c4(runs)
    e5, plausibility = check_e5(runs)
    e6, tracking = check_e6(runs)
    r1, robustness = low_mu(rows)
    checks = [e1, *check_e2(runs), e3, e4, c4, *e5, e6, r1]
    configs = {}
    for name, overrides in CONFIGS.items():
        cfg, missing = configured(overrides)
        configs[name] = {
            "overrides": {k: str(v) for k, v in overrides.items()},
            "not_in_config": missing,
            "alpha_min_deg": cfg.gates.alpha_min_deg,
            "fx_max": cfg.gates.fx_max,
            "fx_rel": getattr(cfg.gates, "fx_rel", None),
        }
    out: dict[str, Any] = json_ready(
        {
            "grid": "quick" if quick else "full",
            "checks": [c.as_dict() for c in checks],
            "all_pass": all(
                c.passed for c in checks if c.name[:2] in ("E1", "E2", "E3", "E4", "E5", "E6")
            ),
            "configs": configs,
            "coverage": coverage,
            "combined_slip": combined,
            "x_max_0.21": compare_config(rows, "x_max 0.21"),
            "calibration": calibration,
            "calibration_unquantised": calibration_unquantised,
            "plausibility": plausibility,
            "tracking": tracking,
            "transient_sine_steer": transient(runs),
            "low_mu_errors": robustness,
            "wear_unconfigured": {
                r["label"]: {"p99_abs_err": r["p99_abs_err"], "bound": r["bound"]}
                for r in _row(rows, family="wear_unconfigured")
            },
            "points": rows,
        }
    )
    return out


def json_ready(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer | np.bool_):
        return obj.item()
    return obj
