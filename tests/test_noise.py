"""The calibrated mu_std (docs/mu-std.md): the online noise estimate against known noise of
every type, the propagation with correlated noise, the frame encoding, and the goal measured
through the service's core on decoded frames."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import can
import numpy as np
import pytest
from scipy import signal

from tiremu.daemon.config import DEFAULT_CONFIG, NOISE_FLOOR, load_config
from tiremu.daemon.frames import EstimateFields, estimate_payloads
from tiremu.dbc import WHEELS, load_reference
from tiremu.dbc.quality import Quality
from tiremu.estimator import EstimatorConfig, SensorNoise, brush_forces, estimate
from tiremu.estimator.filters import StreamingLowPass
from tiremu.estimator.noise import (
    LEAK,
    SHORT_LAG,
    NoiseEstimator,
    lags_for,
    least_contaminated,
    robust_covariance,
)
from tiremu.replay.offline import replay_log
from tiremu.sim.presets import load_preset
from tiremu.sim.response import build_table
from tiremu.sim.sensors import (
    NOISE_TYPES,
    TRANSDUCER,
    NoiseModel,
    SensorSpec,
    noisy_sensors,
    sample,
)
from tiremu.sim.vehicle_frames import merge, scenario_blocks

FS, TICK, CUTOFF = 500.0, 0.01, 10.0
PER_TICK = round(FS * TICK)
LAGS = lags_for(CUTOFF, TICK)  # as the daemon: (8, 15) ticks
CHANNELS = ("fy", "mz", "fz")
LEVEL = {"fy": 10.0, "mz": 0.5, "fz": 20.0}  # the simulator's default per-sample sigma
# the four types of docs/mu-std.md section 5, and all of them at once
MODELS = {k: NoiseModel.named(k) for k in NOISE_TYPES} | {
    "ar1+correlated+quantised": NoiseModel(
        ar1_corner_hz=5.0,
        correlation=(("fy", "mz", 0.5),),
        quanta=NoiseModel.named("quantised").quanta,
    ),
}


def feed(est: NoiseEstimator, rows: np.ndarray) -> list[np.ndarray | None]:
    """Every row fed, one per tick, no gap: the covariance at each tick."""
    n = rows.shape[0]
    return est.run(rows, np.ones(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_))


def _filtered_ticks(x: np.ndarray) -> np.ndarray:
    """What the daemon's estimator sees: the low-pass output at the last sample of a tick."""
    y = StreamingLowPass(CUTOFF, FS).process(x)
    return y[PER_TICK - 1 :: PER_TICK]


def _signal(t: np.ndarray) -> dict[str, np.ndarray]:
    """Slopes and slow swings (0.1-0.3 Hz), as on a steering sweep."""
    return {
        "fy": 2500.0 + 20.0 * t + 400.0 * np.sin(2 * np.pi * 0.2 * t),
        "mz": -20.0 + 0.05 * t + 4.0 * np.sin(2 * np.pi * 0.3 * t),
        "fz": 4000.0 - 3.0 * t + 150.0 * np.sin(2 * np.pi * 0.1 * t),
    }


def _noisy_run(model: NoiseModel, duration: float, seed: int, scale: float = 1.0):
    """(filtered noisy ticks, filtered noise-only ticks), each (n_ticks, 3)."""
    t = np.arange(0.0, duration, 1.0 / FS)
    clean = _signal(t)
    spec = SensorSpec(TRANSDUCER, FS, {k: v * scale for k, v in LEVEL.items()}, 0.0, model)
    s = sample(spec, "FR", t, clean, np.random.default_rng(seed))
    noisy = np.column_stack([_filtered_ticks(s.channels[k]) for k in CHANNELS])
    noise = np.column_stack([_filtered_ticks(s.channels[k] - clean[k]) for k in CHANNELS])
    return noisy, noise


def _sigma_rho(cov: np.ndarray) -> tuple[np.ndarray, float]:
    sigma = np.sqrt(np.diag(cov))
    return sigma, float(cov[0, 1] / (sigma[0] * sigma[1]))


@pytest.mark.parametrize("kind", list(MODELS))
def test_estimate_matches_the_filtered_noise(kind):
    """Against the noise itself, filtered as the daemon filters it (independent reference):
    over 19 windows of 10 s the estimated sigma's mean lies within -7 % / +5 % and each
    window within 30 % (the scatter of ~100 independent ticks); the Fy-Mz correlation's
    mean within 0.05 and each window's within 0.3 (3 sigma of a correlation from ~100
    independent ticks). The signal's slopes and swings do not enter."""
    noisy, noise = _noisy_run(MODELS[kind], 200.0, seed=11)
    ref_sigma, ref_rho = _sigma_rho(np.cov(noise[200:].T))
    est = NoiseEstimator(3, lags=LAGS, window=1000)
    ratios, rhos = [], []
    for k in range(1000, noisy.shape[0] + 1, 1000):
        cov = feed(est, noisy[k - 1000 : k])[-1]
        assert cov is not None
        sigma, rho = _sigma_rho(cov)
        ratios.append(sigma / ref_sigma)
        rhos.append(rho)
    ratio, rho_a = np.array(ratios[1:]), np.array(rhos[1:])  # the first holds the start-up
    assert np.all((ratio.mean(axis=0) > 0.93) & (ratio.mean(axis=0) < 1.05)), ratio.mean(axis=0)
    assert np.all(np.abs(ratio - 1.0) < 0.3)
    assert abs(rho_a.mean() - ref_rho) < 0.05
    assert np.all(np.abs(rho_a - ref_rho) < 0.3)


def test_white_noise_against_the_filter_gain():
    """White noise: the filtered sigma is sigma * sqrt(sum h^2) (the filter's noise gain)."""
    impulse = np.zeros(5000)
    impulse[0] = 1.0
    h = signal.sosfilt(StreamingLowPass(CUTOFF, FS).sos, impulse)  # from rest
    gain = float(np.sqrt(np.sum(h * h)))
    assert 0.2 < gain < 0.22  # about 2 * 10 Hz * 1.11 / 500 Hz of the variance
    noisy, _ = _noisy_run(NoiseModel.named("white"), 100.0, seed=3)
    est = NoiseEstimator(3, lags=LAGS, window=5000)
    cov = feed(est, noisy[100:])[-1]
    assert cov is not None
    expected = gain * np.array([LEVEL[k] for k in CHANNELS])
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), expected, rtol=0.08)


def test_coloured_noise_passes_the_filter_and_a_sample_differencer_misses_it():
    """AR(1) at 5 Hz: most of its power lies below the 10 Hz cutoff, so the filtered sigma
    is close to the per-sample one; a differencing estimate of the raw samples times the
    filter's gain (exact for white noise) would understate it about 16-fold."""
    noisy, noise = _noisy_run(NoiseModel.named("ar1"), 100.0, seed=5)
    ref = noise[100:].std(axis=0)
    assert np.all(ref > 0.75 * np.array([LEVEL[k] for k in CHANNELS]))
    t = np.arange(0.0, 100.0, 1.0 / FS)
    spec = SensorSpec(TRANSDUCER, FS, LEVEL, 0.0, NoiseModel.named("ar1"))
    raw = sample(spec, "FR", t, _signal(t), np.random.default_rng(5)).channels["fy"]
    white_guess = np.median(np.abs(np.diff(raw))) * 1.4826 / np.sqrt(2.0) * 0.21
    assert white_guess < ref[0] / 10.0
    est = NoiseEstimator(3, lags=LAGS, window=5000)
    cov = feed(est, noisy[100:])[-1]
    assert cov is not None
    ratio = np.sqrt(np.diag(cov)) / ref
    assert np.all((ratio > 0.93) & (ratio < 1.05)), ratio


@pytest.mark.parametrize("corner_hz", [5.0, 7.0])
def test_ar1_noise_against_its_analytic_filtered_sigma(corner_hz):
    """AR(1) noise x[n] = p x[n-1] + sqrt(1 - p^2) w[n] (unit variance) behind the 10 Hz
    filter: its true filtered sigma is sqrt(sum g^2), g the impulse response of the AR(1)
    recursion followed by the filter (independent of the estimator). At the short lag
    (80 ms) this noise is still correlated (+0.11 at 5 Hz), which lowered the former
    estimate (the smaller of the long lag and the short one x1.1) by 7 % at 5 Hz; over 60
    windows of 10 s on a signal with a slope and a 0.2 Hz swing the mean estimate lies
    within 5 % of the true sigma, each window within 30 %."""
    p = np.exp(-2.0 * np.pi * corner_hz / FS)
    impulse = np.zeros(20_000)
    impulse[0] = 1.0
    ar1 = signal.lfilter([np.sqrt(1.0 - p * p)], [1.0, -p], impulse)
    true_sigma = float(np.sqrt(np.sum(signal.sosfilt(StreamingLowPass(CUTOFF, FS).sos, ar1) ** 2)))
    rng = np.random.default_rng(21)
    n = round(610.0 * FS)
    x0 = rng.normal()  # stationary from the first sample
    raw = signal.lfilter([np.sqrt(1.0 - p * p)], [1.0, -p], rng.normal(size=n), zi=[p * x0])[0]
    t = np.arange(n) / FS
    ticks = _filtered_ticks(5.0 * t + 40.0 * np.sin(2.0 * np.pi * 0.2 * t) + raw)[1000:]
    est = NoiseEstimator(1, lags=LAGS, window=1000)
    ratios = []
    for k in range(1000, ticks.size + 1, 1000):
        cov = feed(est, ticks[k - 1000 : k, None])[-1]
        assert cov is not None
        ratios.append(float(np.sqrt(cov[0, 0])) / true_sigma)
    ratio = np.array(ratios)
    assert ratio.size == 60
    assert abs(ratio.mean() - 1.0) < 0.05, ratio.mean()
    assert np.all(np.abs(ratio - 1.0) < 0.3), ratio


def test_the_long_lag_unless_a_signal_leaked_into_it():
    """Per channel the long lag's variance while it is within LEAK times the short lag's
    (the noise's own correlation), the short lag's x SHORT_LAG beyond (a sweep leaked into
    the long lag); the correlation from the short lag in either case."""
    short = np.array([[4.0, 1.0], [1.0, 1.0]])  # rho 0.5
    long_ = np.array([[4.8, -3.0], [-3.0, 9.0]])  # channel 0 within LEAK, channel 1 not
    cov = least_contaminated([short, long_])
    sigma = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(sigma**2, [4.8, SHORT_LAG * 1.0])
    assert 1.2 < LEAK < 9.0
    np.testing.assert_allclose(cov[0, 1] / (sigma[0] * sigma[1]), 0.5)


def test_runs_cut_anywhere_give_the_tick_by_tick_covariances():
    """The same ticks (rows, rows not fed, gaps) as one run, as runs of random lengths and
    tick by tick: the same covariance at every tick, recomputed at the same ticks."""
    noisy, _ = _noisy_run(NoiseModel.named("correlated"), 10.0, seed=2)
    rng = np.random.default_rng(2)
    fed = rng.random(noisy.shape[0]) > 0.05
    gaps = rng.random(noisy.shape[0]) < 0.01
    outs = []
    for cuts in ([noisy.shape[0]], rng.integers(1, 200, 40), [1] * noisy.shape[0]):
        est = NoiseEstimator(3, lags=LAGS, window=300, refresh=7)
        got, start = [], 0
        for n in cuts:
            got += est.run(
                noisy[start : start + n], fed[start : start + n], gaps[start : start + n]
            )
            start += n
        got += est.run(noisy[start:], fed[start:], gaps[start:])
        outs.append(got)
    whole, pieces, ticks = outs
    assert len(whole) == noisy.shape[0] and whole[-1] is not None
    changes = [[k for k in range(1, len(o)) if o[k] is not o[k - 1]] for o in outs]
    assert changes[0] == changes[1] == changes[2] and len(changes[0]) > 10
    for a, b, c in zip(whole, pieces, ticks, strict=True):
        assert (a is None) == (b is None) == (c is None)
        if a is not None:
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(a, c)


def test_warm_up_gap_and_transient():
    est = NoiseEstimator(1, lags=(5,), order=3, window=1000, min_count=20)
    rng = np.random.default_rng(1)
    assert feed(est, rng.normal(0.0, 1.0, (34, 1)))[-1] is None  # 34 - 3 * 5 = 19 differences
    est.gap()
    # a new run: still no difference across it
    assert feed(est, rng.normal(0.0, 1.0, (10, 1)))[-1] is None and est.count == 19
    before = feed(est, rng.normal(0.0, 1.0, (1000, 1)))[-1]
    assert before is not None and 0.85 < float(before[0, 0]) < 1.15
    # a step of 500 sigma: 15 differences of the window's 1000 see it, winsorised
    after = feed(est, np.full((100, 1), 500.0) + rng.normal(0.0, 1.0, (100, 1)))[-1]
    assert after is not None and float(after[0, 0]) < 1.15 * float(before[0, 0])


def test_robust_covariance_is_exact_for_gaussian_rows():
    rng = np.random.default_rng(4)
    cov = np.array([[4.0, 0.6, -0.2], [0.6, 0.25, 0.0], [-0.2, 0.0, 1.0]])
    d = rng.multivariate_normal(np.zeros(3), cov, 200_000)
    np.testing.assert_allclose(robust_covariance(d), cov, atol=0.02)
    assert np.all(robust_covariance(np.zeros((50, 3))) == 0.0)


@pytest.mark.parametrize("form", ["sign-aware", "magnitude"])
@pytest.mark.parametrize("rho", [-0.5, 0.5])
def test_mu_std_with_correlated_noise_matches_monte_carlo(form, rho):
    """The propagated sigma with a Fy-Mz correlation against the spread of estimates from
    correlated Gaussian inputs (independent reference), on both sides (sign of Fy)."""
    noise = SensorNoise(fy=40.0, mz=0.3, fz=15.0, rho_fy_mz=rho, rho_mz_fz=0.2)
    cfg = EstimatorConfig(trail_form=form, noise=noise)
    a, fz, c_p = 0.0555, 4000.0, 1.2174e7
    rng = np.random.default_rng(9)
    cov = np.array(
        [
            [1600.0, rho * 40.0 * 0.3, 0.0],
            [rho * 40.0 * 0.3, 0.09, 0.2 * 0.3 * 15.0],
            [0.0, 0.2 * 0.3 * 15.0, 225.0],
        ]
    )
    for side in (1.0, -1.0):
        f = brush_forces(np.deg2rad(side * 3.0), 1.0, fz, a, c_p)
        predicted = float(estimate(f.fy, fz, f.mz, a, cfg).mu_std)
        d = rng.multivariate_normal(np.zeros(3), cov, 200_000)
        e = estimate(f.fy + d[:, 0], fz + d[:, 2], f.mz + d[:, 1], a, cfg)
        assert float(np.nanstd(e.mu)) == pytest.approx(predicted, rel=0.05)
    quiet = replace(noise, rho_fy_mz=0.0, rho_mz_fz=0.0)
    independent = float(estimate(f.fy, fz, f.mz, a, replace(cfg, noise=quiet)).mu_std)
    assert predicted != pytest.approx(independent, rel=0.05)  # the correlation matters


def test_from_covariance_keeps_correlation_and_applies_the_floor():
    cov = np.array([[4.0, 0.3, 0.0], [0.3, 0.09, 0.0], [0.0, 0.0, 0.0]])
    n = SensorNoise.from_covariance(cov, SensorNoise(fy=0.5, mz=0.5, fz=1.0))
    assert (n.fy, n.mz, n.fz) == (2.0, 0.5, 1.0)
    assert n.rho_fy_mz == pytest.approx(0.5) and n.rho_fy_fz == 0.0
    with pytest.raises(ValueError, match="rho_fy_mz"):
        SensorNoise(rho_fy_mz=1.5)


@pytest.mark.parametrize(
    ("value", "raw"), [(0.0, 1), (1e-9, 1), (0.002, 1), (0.0041, 3), (0.004, 2), (9.0, 253)]
)
def test_mu_std_is_rounded_up_never_to_zero(value, raw):
    fields = EstimateFields(0.9, Quality.VALID, value, 0.1, 3.0, False)
    assert (int(estimate_payloads([fields])[0]) >> 31) & 0xFF == raw


def test_shipped_floor_is_below_a_good_transducer_after_the_filter():
    """The floor sits below the simulator's x0.5 white noise after the filter (its smallest
    calibrated level), so the estimate, not the floor, sets sigma on clean sensors."""
    gain = 0.21  # the filter's noise gain on white noise (test above)
    cfg = load_config(DEFAULT_CONFIG)
    assert cfg.noise_estimation.mode == "estimated"
    for k, floor in zip(CHANNELS, (cfg.noise.fy, cfg.noise.mz, cfg.noise.fz), strict=True):
        assert floor < 0.5 * gain * LEVEL[k]
    assert cfg.noise == NOISE_FLOOR


# ---- the goal through the service's core, on decoded frames (docs/mu-std.md section 7) ----

DB = load_reference()
WHEEL_TYPES = dict(zip(WHEELS, NOISE_TYPES, strict=True))  # one noise type per wheel
BANDS = {"lambda 0.6-0.75": (2.5, 3.0), "lambda 0.3-0.55": (4.5, 5.0)}  # slip angles [deg]
SEGMENT_S, SETTLE_S, SPACING = 12.0, 1.0, 10  # ticks 0.1 s apart: beyond the correlation time
FZ, SPEED = 4000.0, 20.0
# 4 bits of mu_std: rounding up to the next bit (0.002) can make a Gaussian error's share
# within 1 sigma P(|z| < 1 + 0.002 / sigma): 0.82 at 3 bits, at most 0.80 from 4 on
RESOLVED_STD = 0.008


def _four_wheel_config(tmp_path: Path):
    """The shipped config with its FR wheel repeated on the other three positions."""
    text = DEFAULT_CONFIG.read_text()
    start = text.index("[wheels.FR]")
    fr = text[start:]
    extra = []
    for w in ("FL", "RL", "RR"):
        fid = DB.get_message_by_name(f"EST_{w}").frame_id
        block = fr.replace("_FR", f"_{w}").replace("wheels.FR", f"wheels.{w}")
        extra.append(re.sub(r"0x301\b", hex(fid), block))
    path = tmp_path / "tiremu.toml"
    path.write_text(text + "\n" + "\n".join(extra))
    path.chmod(0o644)
    return load_config(path)


def _forces(model: str, alpha_deg: float) -> tuple[float, float, float]:
    """ISO (Fy, Mz) and the truth's lambda at a steady slip angle, mu = 1, Fz = 4 kN."""
    al = np.deg2rad(alpha_deg)
    if model == "brush":
        a, c_p = 0.0555, 1.2174e7
        f = brush_forces(al, 1.0, FZ, a, c_p)
        lam = 1.0 - np.tan(al) / (3.0 * FZ / (2.0 * c_p * a * a))
        return float(f.fy), float(f.mz), float(lam)
    table = build_table(load_preset("faithful"), 2.4, "new", [1.0], [SPEED], [FZ], [al])
    # the table has Pacejka's signs: ISO Fy and Mz are their negatives
    return -float(table.fy.ravel()[0]), -float(table.mz.ravel()[0]), float(table.lam.ravel()[0])


def _drive(model: str, scale: float, segment_s: float, seed: int):
    """Steady segments at the bands' slip angles on all four wheels; frames of the sensors."""
    alphas = [a for pair in BANDS.values() for a in pair]
    points = [_forces(model, a) for a in alphas]
    t = np.arange(0.0, segment_s * len(alphas), 0.002)
    seg = np.minimum((t // segment_s).astype(int), len(alphas) - 1)
    truth = {
        "fx": np.zeros(t.size),
        "fy": np.array([p[0] for p in points])[seg],
        "mz": np.array([p[1] for p in points])[seg],
        "fz": np.full(t.size, FZ),
        "speed": np.full(t.size, SPEED),
        "slip_angle": np.deg2rad(np.array(alphas))[seg],
        "pressure": np.full(t.size, 2.4),
    }
    rng = np.random.default_rng(seed)
    streams = []
    for w in WHEELS:
        for spec in noisy_sensors(WHEEL_TYPES[w], scale):
            if spec.name != "truth":
                streams.append(sample(spec, w, t, truth, rng))
    tt, ids, payloads = merge(scenario_blocks(SimpleNamespace(streams=streams), DB))
    frames = (
        (float(ti), None, can.Message(arbitration_id=int(i), data=p, is_extended_id=False))
        for ti, i, p in zip(tt, ids, payloads, strict=True)
    )
    return frames, [p[2] for p in points]


def _decoded(result) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(mu, mu_std, VALID) per wheel and tick from the estimate frames the core built."""
    ids = {DB.get_message_by_name(f"EST_{w}").frame_id: w for w in WHEELS}
    cols: dict[str, list[tuple[float, float, bool]]] = {w: [] for w in WHEELS}
    for fid, data in result.sent:
        if fid in ids:
            d = DB.decode_message(fid, data, decode_choices=False)
            valid = int(d["Quality"]) == int(Quality.VALID)
            cols[ids[fid]].append((float(d["Mu"]), float(d["MuStd"]), valid))
    return {w: tuple(np.array(c).T) for w, c in cols.items()}


def _segment_ticks(k: int, segment_s: float, settle_s: float) -> np.ndarray:
    start = round((k * segment_s + settle_s) / TICK)
    return np.arange(start, round((k + 1) * segment_s / TICK) - 1)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["brush", "faithful"])
@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0])
def test_mu_std_is_calibrated_through_the_core(tmp_path, model, scale):
    """With the shipped config, per band and noise type, >= 200 independent VALID ticks:
    90-99 % within 2 mu_std and 55-80 % within 1 mu_std of the noise-free drive's estimate
    (the noise-induced error only). Where mu_std is within 4 bits of the frame's bit
    (0.002, rounded up), only the lower bounds can hold: a rounded-up sigma is never
    understated (docs/mu-std.md section 7)."""
    cfg = _four_wheel_config(tmp_path)
    frames, lams = _drive(model, scale, SEGMENT_S, seed=round(100 * scale))
    noisy = _decoded(replay_log(frames, cfg))
    clean_frames, _ = _drive(model, 0.0, 3.0, seed=0)
    clean = _decoded(replay_log(clean_frames, cfg))
    report = []
    for w, kind in WHEEL_TYPES.items():
        mu, std, valid = noisy[w]
        c_mu, _, c_valid = clean[w]
        for b, (band, pair) in enumerate(BANDS.items()):
            errors, sigmas = [], []
            for j in range(len(pair)):
                k = 2 * b + j
                assert 0.2 < lams[k] < 0.8
                reference = c_mu[_segment_ticks(k, 3.0, 2.0)]
                assert c_valid[_segment_ticks(k, 3.0, 2.0)].all()
                assert np.ptp(reference) <= 0.001  # one bit: the clean drive is steady
                ticks = _segment_ticks(k, SEGMENT_S, SETTLE_S)[::SPACING]
                ticks = ticks[valid[ticks].astype(bool)]
                errors.append(mu[ticks] - reference[0])
                sigmas.append(std[ticks])
            err, sig = np.concatenate(errors), np.concatenate(sigmas)
            # decoded values are multiples of their bits: a tie counts as within
            within1 = float(np.mean(np.abs(err) <= sig + 1e-9))
            within2 = float(np.mean(np.abs(err) <= 2.0 * sig + 1e-9))
            report.append((kind, band, err.size, within1, within2, float(np.median(sig))))
            assert err.size >= 200, report[-1]
            assert within1 >= 0.55 and within2 >= 0.90, report[-1]
            if np.median(sig) >= RESOLVED_STD:
                assert within1 <= 0.80 and within2 <= 0.99, report[-1]


@pytest.mark.parametrize("mode", ["estimated", "fixed"])
def test_core_sends_the_propagated_noise_rounded_up(tmp_path, mode):
    """Noise-free frames through the shipped config: estimated, sigma is the floor; fixed,
    the configured values (here the simulator's per-sample levels). The frame carries the
    propagated mu_std rounded up to the next bit."""
    text = DEFAULT_CONFIG.read_text()
    noise = NOISE_FLOOR
    if mode == "fixed":
        noise = SensorNoise(fy=10.0, mz=0.5, fz=20.0)
        text = re.sub(r'mode = "estimated"', 'mode = "fixed"', text)
        for key, v in (("fy_n", 10.0), ("mz_nm", 0.5), ("fz_n", 20.0)):
            text = re.sub(rf"^{key} = [0-9.]+", f"{key} = {v}", text, flags=re.M)
    path = tmp_path / "tiremu.toml"
    path.write_text(text)
    path.chmod(0o644)
    cfg = load_config(path)
    assert cfg.noise == noise and cfg.noise_estimation.mode == mode
    frames, _ = _drive("brush", 0.0, 2.5, seed=0)
    _, std, valid = _decoded(replay_log(frames, cfg))["FR"]
    fy, mz, _ = _forces("brush", BANDS["lambda 0.6-0.75"][0])
    a = 0.0555  # the shipped config's half-length at 2.4 bar, new, 4 kN
    expected = float(estimate(fy, FZ, mz, a, EstimatorConfig(noise=noise)).mu_std)
    ticks = np.arange(190, 249)  # the first segment, after the warm-up (about 1 s of ticks)
    assert valid[ticks].all()
    np.testing.assert_allclose(std[ticks], np.ceil(expected / 0.002 - 1e-6) * 0.002, atol=1e-9)
