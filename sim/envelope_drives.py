"""Drives for the operating-envelope report: steady-state curves over slip, with a held
drive or brake force, turned into slow slip-angle ramps and sampled by the sensors
(docs/envelope.md, "Drives").

A grid point's curves are solved once on a grid of slip fractions s = |alpha| / alpha_sl
(alpha_sl: the brush model's sliding angle arctan(1/theta)), all points of a preset in one
vectorised TreadSim call. A point with |Fx|/Fz = r != 0 is first solved on a
grid of longitudinal slips kappa (at a coarser slip grid); the kappa that gives Fx = r Fz
at each slip angle is interpolated and solved again, so every curve point is an exact
TreadSim steady state (its Fx is the model's, close to the target). The ``brush`` source
is the analytic brush model (estimator.brush), for checks that must not depend on
TreadSim.

Signs: curves are solved at Pacejka alpha > 0 and emitted in ISO wheel axes
(alpha_ISO = -alpha_P, Fx, Fy and Mz unchanged, docs/envelope.md "Drives"), so a ramp has
alpha_ISO < 0. A sine steer restores the sign of Fy and Mz from alpha (pure side slip is
odd in alpha). Pure functions of their arguments and the seed: no clock, file or bus.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from tiremu.estimator import brush_forces, sliding_limit_angle
from tiremu.sim.model import solve
from tiremu.sim.presets import load_preset
from tiremu.sim.scenarios import ScenarioResult
from tiremu.sim.sensors import SensorSpec, SensorStream, noisy_sensors, sample

FloatArray = NDArray[np.float64]
DEG = np.pi / 180.0
KAPPA_GRID = np.array([0.0, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16])
BASE_RATE_HZ = 100.0
WHEEL = "FR"
CHANNELS = ("alpha", "fx", "fy", "mz", "lam", "mu_act")


@dataclass(frozen=True)
class Point:
    """One operating point of the envelope: tyre, surface, load and held drive/brake force.

    ``a_scale`` scales the simulated contact length against the estimator's Table 1 value
    (a contact-length error of the estimator of 1/a_scale - 1).
    """

    preset: str  # "faithful", "paper" or "brush" (the analytic brush model, estimator.brush)
    mu: float  # surface friction level mu0 of the new tyre
    fx_ratio: float = 0.0  # held Fx / Fz
    fz: float = 4000.0  # N
    pressure: float = 2.4  # bar
    wear: str = "new"
    speed: float = 20.0  # m/s
    a_scale: float = 1.0


@dataclass(frozen=True)
class Curves:
    """Steady states of one point on its slip grid (ISO axes; alpha < 0, decreasing)."""

    point: Point
    alpha: FloatArray  # rad, ISO
    fx: FloatArray  # N
    fy: FloatArray
    mz: FloatArray  # Nm
    lam: FloatArray  # adhesion fraction (simulator's truth)
    mu_act: FloatArray  # friction at the actual sliding speed (as `sim assess` check I9)
    alpha_slide: float  # rad, brush sliding angle alpha_sl (> 0)
    a: float  # m, the simulated contact half-length
    iterations: int  # carcass iterations of the worst point


def slip_grid(s_max: float = 1.3, n: int = 40) -> FloatArray:
    """Slip fractions s = |alpha| / alpha_sl from 0 to s_max."""
    return np.linspace(0.0, s_max, n)


def _tyre_fields(p: Point) -> dict[str, float]:
    """The tyre state of a point: the preset's tyre at the point's load, a by its vertical law."""
    preset = load_preset("faithful" if p.preset == "brush" else p.preset)
    base = preset.tire(p.pressure, p.wear, fz=p.fz, v_c=p.speed, mu0=p.mu)
    a = float(preset.vertical.half_length(p.fz, float(np.asarray(base.a)))) * p.a_scale
    out = {k: float(np.asarray(getattr(base, k))) for k in base.__dataclass_fields__}
    out["a"] = a
    return out


def solve_points(points: Sequence[Point], s: FloatArray | None = None) -> list[Curves]:
    """Curves of every point; TreadSim points of one preset are solved together."""
    grid = slip_grid() if s is None else s
    out: dict[int, Curves] = {}
    for name in sorted({p.preset for p in points}):
        idx = [i for i, p in enumerate(points) if p.preset == name]
        sub = [points[i] for i in idx]
        curves = _brush(sub, grid) if name == "brush" else _treadsim(name, sub, grid)
        out.update(zip(idx, curves, strict=True))
    return [out[i] for i in range(len(points))]


def _brush(points: Sequence[Point], s: FloatArray) -> list[Curves]:
    out = []
    for p in points:
        f = _tyre_fields(p)
        a_sl = float(sliding_limit_angle(f["mu0"], p.fz, f["a"], f["c_p"]))
        al = -s * a_sl  # ISO
        b = brush_forces(al, f["mu0"], p.fz, f["a"], f["c_p"])
        mu = np.full(s.shape, f["mu0"])
        out.append(Curves(p, al, np.zeros(s.shape), b.fy, b.mz, b.lam, mu, a_sl, f["a"], 0))
    return out


def _treadsim(name: str, points: Sequence[Point], s: FloatArray) -> list[Curves]:
    """TreadSim curves; drive/brake points through the kappa interpolation of the docstring."""
    preset = load_preset(name)
    opt = preset.options.with_(max_iter=300)
    fields = [_tyre_fields(p) for p in points]
    a_sl = np.array(
        [float(sliding_limit_angle(f["mu0"], f["fz"], f["a"], f["c_p"])) for f in fields]
    )
    alpha_p = a_sl[:, None] * s[None, :]  # Pacejka alpha >= 0, (P, S)
    cols = {k: np.array([f[k] for f in fields]) for k in fields[0]}
    base = preset.tire(2.4)
    target = np.array([p.fx_ratio * p.fz for p in points])
    kappa = np.zeros(alpha_p.shape)
    driven = np.flatnonzero(target != 0.0)
    if driven.size:
        sgn = np.sign(target[driven])
        s_c = np.linspace(s[0], s[-1], 14)  # kappa(s) is smooth: found on a coarser grid
        k_grid = sgn[:, None] * KAPPA_GRID[None, :]  # (D, K)
        sub = base.with_(**{k: v[driven][:, None, None] for k, v in cols.items()})
        al_c = a_sl[driven][:, None, None] * s_c[None, None, :]
        first = solve(al_c, sub, opt, kappa=k_grid[:, :, None])
        for j, d in enumerate(driven):
            # |Fx| rises with |kappa|; clipped at the grid's end (the curve's Fx shows it)
            k_c = [
                np.interp(abs(target[d]), sgn[j] * first.fx[j, :, i], KAPPA_GRID)
                for i in range(s_c.size)
            ]
            kappa[d] = sgn[j] * np.interp(s, s_c, k_c)
    st = solve(alpha_p, base.with_(**{k: v[:, None] for k, v in cols.items()}), opt, kappa=kappa)
    return [
        Curves(
            p,
            -alpha_p[i],
            st.fx[i],
            st.fy[i],
            st.mz[i],
            st.lam[i],
            st.mu_b[i],
            float(a_sl[i]),
            fields[i]["a"],
            int(st.iterations[i].max()),
        )
        for i, p in enumerate(points)
    ]


@dataclass(frozen=True)
class Segment:
    """A stretch of a drive on one point's curves: alpha_ISO from start to end [rad]."""

    curves: Curves
    alpha_start: float
    alpha_end: float
    duration: float  # s
    sine: tuple[float, float] | None = None  # (amplitude [rad], frequency [Hz]) instead
    tag: int = 0  # which of the drive's points the ticks belong to (-1: none)


@dataclass(frozen=True)
class DriveTruth:
    """Base-rate truth of a drive (ISO axes)."""

    t: FloatArray
    alpha: FloatArray  # rad
    fx: FloatArray
    fy: FloatArray
    fz: FloatArray
    mz: FloatArray
    lam: FloatArray
    mu_act: FloatArray
    mu0: FloatArray  # the surface level (new tyre)
    alpha_slide: FloatArray  # rad
    speed: FloatArray
    pressure: FloatArray
    tag: FloatArray  # the segment's tag


def _on_curve(c: Curves, alpha: FloatArray) -> dict[str, FloatArray]:
    """Curve values at ISO slip angles of either sign (odd in alpha; the curve has alpha <= 0)."""
    mag = -np.abs(alpha)
    order = np.argsort(c.alpha)
    sgn = np.where(alpha > 0, -1.0, 1.0)
    vals = {k: np.interp(mag, c.alpha[order], getattr(c, k)[order]) for k in CHANNELS[1:]}
    for k in ("fy", "mz"):
        vals[k] = sgn * vals[k]
    vals["alpha"] = alpha
    return vals


def drive_truth(segments: Sequence[Segment], rate_hz: float = BASE_RATE_HZ) -> DriveTruth:
    """Concatenate segments into one base-rate drive (each segment linear in alpha or a sine)."""
    parts: dict[str, list[FloatArray]] = {
        k: [] for k in ("t", *CHANNELS, "fz", "mu0", "alpha_slide", "speed", "pressure", "tag")
    }
    t0 = 0.0
    for seg in segments:
        n = max(round(seg.duration * rate_hz), 1)
        tau = np.arange(n) / rate_hz
        if seg.sine is None:
            al = seg.alpha_start + (seg.alpha_end - seg.alpha_start) * tau / seg.duration
        else:
            al = seg.sine[0] * np.sin(2.0 * np.pi * seg.sine[1] * tau)
        vals = _on_curve(seg.curves, al)
        p = seg.curves.point
        vals |= {
            "t": t0 + tau,
            "fz": np.full(n, p.fz),
            "mu0": np.full(n, p.mu),
            "alpha_slide": np.full(n, seg.curves.alpha_slide),
            "speed": np.full(n, p.speed),
            "pressure": np.full(n, p.pressure),
            "tag": np.full(n, float(seg.tag)),
        }
        for k, v in vals.items():
            parts[k].append(np.asarray(v, dtype=np.float64))
        t0 += n / rate_hz
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return DriveTruth(**cat)


def ramps(
    curves: Sequence[Curves], ramp_s: float, lead: float, s_end: float = 1.2
) -> list[Segment]:
    """``lead`` s straight ahead (the service's warm-up), then per curve a slow ramp from
    zero to s_end sliding angles (tagged with the curve's index), a quick continuous return
    (no step, whose filter transient would reach into the tagged ticks) and 0.2 s straight."""
    segs = [Segment(curves[0], 0.0, 0.0, lead, tag=-1)]
    for i, c in enumerate(curves):
        end = -s_end * c.alpha_slide
        segs += [
            Segment(c, 0.0, end, ramp_s, tag=i),
            Segment(c, end, 0.0, 0.3, tag=-1),
            Segment(c, 0.0, 0.0, 0.2, tag=-1),
        ]
    return segs


def sensors(noise_scale: float, kind: str = "white") -> tuple[SensorSpec, ...]:
    """The simulator's transducer, slip and pressure sensors, noise of type ``kind``
    (sim.sensors.NOISE_TYPES) scaled, no dropouts."""
    return tuple(
        replace(s, dropout=0.0) for s in noisy_sensors(kind, noise_scale) if s.name != "truth"
    )


@dataclass(frozen=True)
class Offsets:
    """Errors added to what the transducer reports: offsets and a wrong lever or sign."""

    fy0: float = 0.0  # N
    mz0: float = 0.0  # Nm
    lever: float = 0.0  # m, lever error: Mz += lever * Fx (docs/input-chain.md step 4)
    flip: str = ""  # "", "fy", "mz" or "alpha": that signal's sign is wrong


NO_OFFSETS = Offsets()


def sampled(
    truth: DriveTruth,
    noise_scale: float,
    seed: int,
    offsets: Offsets = NO_OFFSETS,
    kind: str = "white",
) -> ScenarioResult:
    """The drive as the sensors report it, in the scenario result form the feeder encodes."""
    rng = np.random.default_rng(seed)
    sgn = {k: (-1.0 if offsets.flip == k else 1.0) for k in ("fy", "mz", "alpha")}
    base = {
        "fx": truth.fx,
        "fy": sgn["fy"] * truth.fy + offsets.fy0,
        "fz": truth.fz,
        "mz": sgn["mz"] * truth.mz + offsets.mz0 + offsets.lever * truth.fx,
        "slip_angle": sgn["alpha"] * truth.alpha,
        "speed": truth.speed,
        "pressure": truth.pressure,
    }
    streams: list[SensorStream] = [
        sample(spec, WHEEL, truth.t, base, rng) for spec in sensors(noise_scale, kind)
    ]
    return ScenarioResult("envelope", truth.t, {}, tuple(streams), np.zeros(truth.t.size, bool))
