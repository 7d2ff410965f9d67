"""An independent check of the shipped service: a brush-model CAN log with known mu segments.

The tyre here is written from the textbook brush model (Fiala's parabolic pressure, one
stiffness, one friction coefficient), not from tiremu's estimator/ or sim/ code, and its
frames are encoded through the reference DBC by cantools. The log runs through
``tiremu estimate`` with the shipped config, once with sensor noise and once without, and
the checks are the contract's: VALID estimates on every surface down to mu = 0.2 (ice), an
error that mu_std accounts for (the brush model has no model error for this estimator; the
noise here is coloured and about twice the simulator's default after the filter), and a
mu_std that is calibrated against the noise-induced error (noisy minus noise-free estimate
at the same tick): 90-99 % within 2 sigma and 55-80 % within 1 sigma (docs/mu-std.md).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from tiremu.cli import main
from tiremu.dbc import load_reference

DB = load_reference()
FZ = 4000.0  # N
A = 0.0555  # m: the contact half-length of the shipped config at 2.4 bar, new, 4 kN
C_ALPHA = 75_000.0  # N/rad: cornering stiffness 2 c_p a^2 of the brush
SPEED = 20.0  # m/s
SEGMENTS = (1.0, 0.6, 0.35, 0.2)  # mu per stretch
SEGMENT_S = 12.0
PERIOD_S = 4.0  # the slip angle sweeps 0 -> peak -> 0 -> -peak -> 0 in this time
LAMBDA_LOW = 0.3  # the sweep's peak: adhesion fraction lambda = 1 - theta tan(alpha)


def brush(alpha: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ISO Fy, Mz and the adhesion fraction of the brush model (parabolic pressure).

    theta = C_alpha / (3 mu Fz); lambda = 1 - theta |tan alpha| (0 when fully sliding);
    Fy = -sgn(alpha) mu Fz (1 - lambda^3); Mz = sgn(alpha) mu Fz a lambda^3 (1 - lambda).
    """
    lam = np.clip(1.0 - C_ALPHA / (3.0 * mu * FZ) * np.abs(np.tan(alpha)), 0.0, 1.0)
    s = np.sign(alpha)
    fy = -s * mu * FZ * (1.0 - lam**3)
    mz = s * mu * FZ * A * lam**3 * (1.0 - lam)
    return fy, mz, lam


def drive(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The true mu and slip angle [rad] at times ``t``: per stretch a sine sweep whose peak
    leaves lambda = LAMBDA_LOW, i.e. well below full sliding on that surface."""
    k = np.minimum((t // SEGMENT_S).astype(int), len(SEGMENTS) - 1)
    mu = np.asarray(SEGMENTS)[k]
    peak = np.arctan((1.0 - LAMBDA_LOW) * 3.0 * mu * FZ / C_ALPHA)
    alpha = peak * np.sin(2.0 * np.pi * (t % SEGMENT_S) / PERIOD_S)
    return mu, alpha


def write_log(path: Path, noisy: bool, seed: int = 7) -> None:
    """A candump log of the FR sensors (transducer 500 Hz, slip sensor 250 Hz, TPMS 10 Hz)."""
    rng = np.random.default_rng(seed)
    total = SEGMENT_S * len(SEGMENTS)
    t = np.arange(0.0, total, 0.002)
    mu, alpha = drive(t)
    fy, mz, _ = brush(alpha, mu)
    n = t.size
    # sensor noise: coloured (AR(1), about 5 Hz) and correlated between Fy and Mz, as a
    # real transducer's is; quantised by the DBC
    rho = np.exp(-2 * np.pi * 5.0 * 0.002)
    white = rng.standard_normal((3, n))
    white[1] = 0.5 * white[0] + np.sqrt(1 - 0.25) * white[1]
    ar = lfilter([np.sqrt(1 - rho**2)], [1.0, -rho], white, axis=1)
    scale = 1.0 if noisy else 0.0
    fy_m = fy + scale * (0.6 * 8.0 * ar[0] + 0.8 * 8.0 * white[0])
    mz_m = mz + scale * (0.6 * 0.4 * ar[1] + 0.8 * 0.4 * white[1])
    fz_m = FZ + scale * 15.0 * white[2]
    alpha_m = np.degrees(alpha) + scale * 0.05 * rng.standard_normal(n)
    f, m = DB.get_message_by_name("WFT_F_FR"), DB.get_message_by_name("WFT_M_FR")
    s, p = DB.get_message_by_name("SLIP_FR"), DB.get_message_by_name("PRES_FR")
    lines = []
    for i in range(n):
        ts = f"({t[i]:.6f}) can0 "
        lines.append(
            ts
            + f"{f.frame_id:03X}#"
            + f.encode({"Fx": 0.0, "Fy": fy_m[i], "Fz": fz_m[i]}).hex().upper()
        )
        lines.append(
            ts
            + f"{m.frame_id:03X}#"
            + m.encode({"Mx": 0.0, "My": 0.0, "Mz": mz_m[i]}).hex().upper()
        )
        if i % 2 == 0:
            a = np.radians(alpha_m[i])
            sig = {
                "Speed": SPEED,
                "Vx": SPEED * np.cos(a),
                "Vy": SPEED * np.sin(a),
                "SlipAngle": alpha_m[i],
            }
            lines.append(ts + f"{s.frame_id:03X}#" + s.encode(sig).hex().upper())
        if i % 50 == 0:
            lines.append(ts + f"{p.frame_id:03X}#" + p.encode({"Pressure": 2.4}).hex().upper())
    path.write_text("\n".join(lines) + "\n")


def estimate(tmp: Path, noisy: bool) -> dict[str, np.ndarray]:
    log, out = tmp / f"drive_{noisy}.log", tmp / f"est_{noisy}.csv"
    write_log(log, noisy)
    assert main(["estimate", str(log), "-o", str(out)]) == 0
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    cols = {k: np.array([r[k] for r in rows]) for k in ("t_s", "quality", "mu", "mu_std")}
    num = {
        k: np.array([float(v) if v not in ("", "NOT_AVAILABLE") else np.nan for v in cols[k]])
        for k in ("t_s", "mu", "mu_std")
    }
    return {**num, "quality": cols["quality"]}


@pytest.fixture(scope="module")
def estimates(tmp_path_factory) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    tmp = tmp_path_factory.mktemp("brushlog")
    return estimate(tmp, noisy=True), estimate(tmp, noisy=False)


@pytest.mark.slow
@pytest.mark.parametrize("mu_true", SEGMENTS)
def test_every_surface_gets_valid_estimates_within_the_bound(estimates, mu_true):
    noisy, _ = estimates
    mu, alpha = drive(noisy["t_s"])
    _, _, lam = brush(alpha, mu)
    here = mu == mu_true
    excited = here & (lam >= LAMBDA_LOW) & (lam <= 0.75)
    valid = noisy["quality"] == "VALID"
    share = np.mean(valid[excited])
    assert share >= 0.5, f"mu {mu_true}: {share:.0%} of the well-excited ticks VALID"
    # the brush model has no model error for this estimator: what is left is sensor noise,
    # which mu_std states; the typical error stays within E2's bound (docs/envelope.md)
    err = np.abs(noisy["mu"][here & valid] - mu_true)
    sigma = noisy["mu_std"][here & valid]
    assert np.median(err) <= max(0.02, 0.05 * mu_true) / 2, (mu_true, np.median(err))
    assert np.mean(err <= 3.0 * sigma + 0.002) >= 0.99, (mu_true, np.quantile(err / sigma, 0.99))


@pytest.mark.slow
def test_mu_std_is_calibrated_against_the_noise_induced_error(estimates):
    noisy, clean = estimates
    n = min(noisy["t_s"].size, clean["t_s"].size)
    both = (noisy["quality"][:n] == "VALID") & (clean["quality"][:n] == "VALID")
    idx = np.flatnonzero(both)
    # independent samples: every tenth tick (100 ms, beyond the 10 Hz filter's correlation)
    idx = idx[np.round(noisy["t_s"][idx] / 0.01).astype(int) % 10 == 0]
    assert idx.size >= 200
    z = np.abs(noisy["mu"][idx] - clean["mu"][idx]) / noisy["mu_std"][idx]
    within1, within2 = np.mean(z <= 1.0), np.mean(z <= 2.0)
    assert 0.90 <= within2 <= 0.99, (within1, within2, idx.size)
    assert 0.55 <= within1 <= 0.80, (within1, within2, idx.size)
