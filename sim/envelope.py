"""The operating envelope (docs/envelope.md): the grid, its drives through the service's
core, and the per-tick truth of every run. The checks E1-E6 are in sim.envelope_checks.

Every run is a drive (sim.envelope_drives) sampled with sensor noise, encoded with the
reference DBC and fed to ``daemon.core.Core`` under one of the configurations of
``CONFIGS`` (sim.envelope_run). The truth of a tick is the simulator's at the tick time
minus the input filter's group delay. Runs are independent and go to a process pool.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tiremu.estimator.filters import StreamingLowPass
from tiremu.sim.envelope_drives import (
    NO_OFFSETS,
    Curves,
    Offsets,
    Point,
    Segment,
    drive_truth,
    ramps,
    sampled,
    solve_points,
)
from tiremu.sim.envelope_run import (
    OLD_BEHAVIOUR,
    Ticks,
    configured,
    encode,
    run_core,
    shipped_config,
)
from tiremu.sim.sensors import NOISE_TYPES

FloatArray = NDArray[np.float64]
DEG = np.pi / 180.0

# name -> overrides of the shipped config (sim.envelope_run); "open": no absolute Fx gate,
# to find the largest |Fx|/Fz the corrected estimate serves (check E3); "x_max 0.21": the
# paper's conditioning gate (kappa_x <= 1.5) in place of the shipped 0.18, compared on the
# pure-slip grid (the model error and the noise grow towards small excitation,
# docs/excitation.md)
CONFIGS: dict[str, dict[str, Any]] = {
    "new": {},
    "old": OLD_BEHAVIOUR,
    "open": {"gates.fx_max": 1.0},
    "x_max 0.21": {"gates.x_max": 0.21},
}


@dataclass(frozen=True)
class Grid:
    """What the envelope covers (docs/envelope.md, "The grid")."""

    mus: tuple[float, ...] = (0.2, 0.3, 0.5, 0.8, 1.0, 1.2)
    # steps of 0.02 up to beyond the shipped fx_max (0.04), so that check E3 sees VALID
    # driven ticks on both sides of the gate, then the coarse levels the gates exclude
    fx_ratios: tuple[float, ...] = (
        -0.15,
        -0.1,
        -0.06,
        -0.04,
        -0.02,
        0.0,
        0.02,
        0.04,
        0.06,
        0.1,
        0.15,
    )
    loads: tuple[float, ...] = (2500.0, 4000.0, 6000.0)
    presets: tuple[str, ...] = ("faithful", "paper")
    noise_levels: tuple[float, ...] = (0.5, 1.0, 2.0)
    # the sub-grid at 4 kN and Fx = 0: (label, speed [m/s], pressure [bar], wear)
    variants: tuple[tuple[str, float, float, str], ...] = (
        ("10 m/s", 10.0, 2.4, "new"),
        ("30 m/s", 30.0, 2.4, "new"),
        ("2.0 bar", 20.0, 2.0, "new"),
        ("2.8 bar", 20.0, 2.8, "new"),
        ("worn", 20.0, 2.4, "worn"),
    )
    # transducer, contact-length and lever errors: the mu <= 0.3, and 0.5 to find
    # the lowest mu served under them (check R1)
    low_mu: tuple[float, ...] = (0.2, 0.3, 0.5)
    ramp_s: float = 1.5  # s, slip ramp of a grid drive
    hold_s: float = 21.0  # s per band of the calibration drives: >= 200 samples (E4)
    sine_hz: tuple[float, ...] = (0.5, 1.0, 2.0)
    sine_mus: tuple[float, ...] = (1.0, 0.5)
    sign_mus: tuple[float, ...] = (0.5, 1.0)
    sign_flips: tuple[str, ...] = ("fy", "mz", "alpha")
    old_presets: tuple[str, ...] = ("faithful",)  # old behaviour under Fx (uncorrected)
    calib_models: tuple[str, ...] = ("brush", "faithful")
    calib_s: tuple[float, ...] = (0.35, 0.6)  # slip fractions of the excitation bands (E4)
    noise_types: tuple[str, ...] = NOISE_TYPES
    sine_offsets: bool = True  # the slalom also with Mz0 +2 Nm and Fy0 -100 N (check E5)
    compare_x_max: bool = True  # the pure-slip grid also under "x_max 0.21" (CONFIGS)


def full_grid() -> Grid:
    return Grid()


def quick_grid() -> Grid:
    """A sub-grid for tests and a first look: faithful preset, 2 mu, 2 Fx levels, 4 kN,
    the brush model's calibration at noise x1 with short holds, one sign and one sine drive."""
    return Grid(
        mus=(0.3, 1.0),
        fx_ratios=(0.0, 0.04),
        loads=(4000.0,),
        presets=("faithful",),
        noise_levels=(1.0,),
        variants=(),
        low_mu=(),
        hold_s=3.0,
        sine_hz=(1.0,),
        sine_mus=(1.0,),
        sign_mus=(1.0,),
        sign_flips=("mz",),
        calib_models=("brush",),
        calib_s=(0.5,),
        noise_types=("white",),
        sine_offsets=False,
        compare_x_max=False,
    )


@dataclass(frozen=True)
class Job:
    """One drive through the core: its points (one per segment tag), noise, errors, config."""

    family: str  # "grid", "variant", "low_mu", "calib", "sign", "step", "sine", "scenario"
    labels: tuple[str, ...]  # per point
    points: tuple[Point, ...]
    segments: tuple[Segment, ...]
    noise: float
    config: str
    seed: int = 0
    offsets: Offsets = NO_OFFSETS
    frames: Any = None  # pre-encoded frames (scenario drives, no truth), else from segments
    kind: str = "white"  # noise type (sim.sensors.NOISE_TYPES)
    # the wear the service is configured for ([wheels.FR.contact] wear); "": the tyre's own
    configured_wear: str = ""


@dataclass(frozen=True)
class Run:
    """The ticks of one point of a drive with the truth at each tick (NaN: none)."""

    family: str
    label: str
    point: Point
    noise: float
    config: str
    offsets: Offsets
    segments: tuple[Segment, ...]  # the whole drive's
    ticks: Ticks
    mu_act: FloatArray
    lam: FloatArray
    alpha_deg: FloatArray  # true slip angle
    fx_fz: FloatArray
    kind: str = "white"  # noise type

    @property
    def err(self) -> FloatArray:
        """mu_actual - mu_estimate (paper eq 6), NaN where no estimate."""
        return np.asarray(self.mu_act - self.ticks.mu)


def _delay_s() -> float:
    """The group delay of the shipped input filter at the transducer rate (section Truth)."""
    cfg = shipped_config()
    return StreamingLowPass(cfg.filter_cutoff_hz, 500.0, cfg.filter_order).group_delay_s


# Fx/Fz of the lever-error drives: the shipped fx_max, the largest drive force the service
# serves, where a lever error d costs most (d Fx in Mz); within fx_rel at mu = 0.2
LEVER_FX = float(shipped_config().gates.fx_max)
WARM_UP_S = 1.2  # s straight ahead before a drive's first point: the online noise
# estimate's first second (docs/mu-std.md), after which mu_std is known


def execute(job: Job) -> list[Run]:
    """Run one drive through the core; one Run per point, with the truth at each tick.
    The service is configured for the tyre's wear, as for any tyre it measures, unless the
    job says otherwise (``configured_wear``)."""
    wear = job.configured_wear or job.points[0].wear
    cfg, _ = configured(CONFIGS[job.config] | {"wheels.*.contact.wear": wear})
    if job.frames is not None:
        ticks = run_core(job.frames, cfg)
        nan = np.full(ticks.t.size, np.nan)
        return [
            Run(
                job.family,
                job.labels[0],
                job.points[0],
                job.noise,
                job.config,
                job.offsets,
                job.segments,
                ticks,
                nan,
                nan,
                nan,
                nan,
            )
        ]
    truth = drive_truth(job.segments)
    ticks = run_core(encode(sampled(truth, job.noise, job.seed, job.offsets, job.kind)), cfg)
    tq = ticks.t - _delay_s()

    def at(v: FloatArray) -> FloatArray:
        return np.interp(tq, truth.t, v, left=np.nan, right=np.nan)

    tag = np.round(at(truth.tag))
    mu_act, lam, alpha, fx = (
        at(truth.mu_act),
        at(truth.lam),
        at(truth.alpha),
        at(truth.fx / truth.fz),
    )
    out = []
    for i, (label, point) in enumerate(zip(job.labels, job.points, strict=True)):
        m = tag == i
        out.append(
            Run(
                job.family,
                label,
                point,
                job.noise,
                job.config,
                job.offsets,
                job.segments,
                ticks.take(m),
                mu_act[m],
                lam[m],
                alpha[m] / DEG,
                fx[m],
                job.kind,
            )
        )
    return out


def _grid_points(g: Grid) -> list[Point]:
    pts = [
        Point(p, mu, r, fz)
        for p in g.presets
        for mu in g.mus
        for r in g.fx_ratios
        for fz in g.loads
    ]
    pts += [
        Point(p, mu, 0.0, 4000.0, pressure, wear, speed)
        for p in g.presets
        for mu in g.mus
        for _, speed, pressure, wear in g.variants
    ]
    pts += [
        Point("faithful", mu, 0.0, 4000.0, a_scale=1.0 + d)
        for mu in g.low_mu
        for d in (0.02, -0.02)
    ]
    pts += [Point("faithful", mu, r, 4000.0) for mu in g.low_mu for r in (0.0, LEVER_FX)]
    pts += [Point(m, 1.0, 0.0, 4000.0) for m in ("brush", "faithful")]
    pts += [Point("faithful", mu, 0.0, 4000.0) for mu in (1.0, 0.5, *g.sine_mus, *g.sign_mus)]
    return list(dict.fromkeys(pts))


def build_jobs(g: Grid) -> list[Job]:
    """Every drive of the report, in a fixed order (the noise seeds follow the order)."""
    pts = _grid_points(g)
    curves = dict(zip(pts, solve_points(pts), strict=True))
    jobs: list[Job] = []
    lead = WARM_UP_S

    def add(
        family: str,
        labels: Sequence[str],
        cs: Sequence[Curves],
        segs: Sequence[Segment],
        noise: float,
        config: str = "new",
        offsets: Offsets = NO_OFFSETS,
        kind: str = "white",
        configured_wear: str = "",
    ) -> None:
        seed = 0 if noise == 0 else len(jobs) + 1
        pts = tuple(c.point for c in cs)
        jobs.append(
            Job(
                family,
                tuple(labels),
                pts,
                tuple(segs),
                noise,
                config,
                seed,
                offsets,
                None,
                kind,
                configured_wear,
            )
        )

    def sweep(
        family: str,
        labels: Sequence[str],
        cs: Sequence[Curves],
        runs: Sequence[tuple[float, str]],
        offsets: Offsets = NO_OFFSETS,
    ) -> None:
        segs = ramps(cs, g.ramp_s, lead)
        for lvl, config in runs:
            add(family, labels, cs, segs, lvl, config, offsets)

    for p in g.presets:
        for fz in g.loads:
            for r in g.fx_ratios:
                cs = [curves[Point(p, mu, r, fz)] for mu in g.mus]
                labels = [f"{p} mu={mu:g} Fx/Fz={r:+g} Fz={fz:g}" for mu in g.mus]
                if r == 0.0:
                    levels = g.noise_levels if p == "faithful" else (1.0,)
                    runs = [(0.0, "new"), *((lvl, "new") for lvl in levels), (1.0, "old")]
                    runs += [(1.0, "x_max 0.21")] if g.compare_x_max else []
                else:
                    runs = [(1.0, "new"), (0.0, "open")]
                    runs += [(1.0, "old")] if p in g.old_presets else []
                sweep("grid", labels, cs, runs)
    for p in g.presets:
        for name, speed, pressure, wear in g.variants:
            cs = [curves[Point(p, mu, 0.0, 4000.0, pressure, wear, speed)] for mu in g.mus]
            labels = [f"{p} mu={mu:g} {name}" for mu in g.mus]
            sweep("variant", labels, cs, [(0.0, "new"), (1.0, "new")])
            if wear != "new":  # the same tyre, the service left configured for a new one
                segs = ramps(cs, g.ramp_s, lead)
                labels = [f"{lb} (configured new)" for lb in labels]
                add("wear_unconfigured", labels, cs, segs, 1.0, configured_wear="new")
    errors = (
        []
        if not g.low_mu
        else [
            ("Mz0 +1 Nm", 0.0, 1.0, Offsets(mz0=1.0)),
            ("Mz0 -1 Nm", 0.0, 1.0, Offsets(mz0=-1.0)),
            ("Fy0 +50 N", 0.0, 1.0, Offsets(fy0=50.0)),
            ("Fy0 -50 N", 0.0, 1.0, Offsets(fy0=-50.0)),
            ("a +2 %", 0.0, 1.02, Offsets()),
            ("a -2 %", 0.0, 0.98, Offsets()),
            ("d +5 mm", LEVER_FX, 1.0, Offsets(lever=0.005)),
            ("d -5 mm", LEVER_FX, 1.0, Offsets(lever=-0.005)),
            (f"Fx/Fz=+{LEVER_FX:g} reference", LEVER_FX, 1.0, Offsets()),
        ]
    )
    for name, r, scale, off in errors:
        cs = [curves[Point("faithful", mu, r, 4000.0, a_scale=scale)] for mu in g.low_mu]
        sweep("low_mu", [f"mu={mu:g} {name}" for mu in g.low_mu], cs, [(1.0, "new")], off)
    _calibration_jobs(g, curves, add)
    _sign_jobs(g, curves, add)
    _step_jobs(curves, add)
    for mu in g.sine_mus:
        c = curves[Point("faithful", mu, 0.0, 4000.0)]
        for f in g.sine_hz:
            segs = [
                Segment(c, 0.0, 0.0, lead, tag=-1),
                Segment(c, 0, 0, 4.0, (0.6 * c.alpha_slide, f)),
            ]
            add("sine", [f"mu={mu:g} {f:g} Hz"], [c], segs, 1.0)
            offsets = (("Mz0 +2 Nm", Offsets(mz0=2.0)), ("Fy0 -100 N", Offsets(fy0=-100.0)))
            for name, off in offsets if g.sine_offsets else ():
                add("sine", [f"mu={mu:g} {f:g} Hz {name}"], [c], segs, 1.0, offsets=off)
    return jobs


def _calibration_jobs(g: Grid, curves: dict[Point, Curves], add: Callable[..., None]) -> None:
    """Long holds in the excitation bands, clean and at each noise level and type (E4)."""
    for model in g.calib_models:
        c = curves[Point(model, 1.0, 0.0, 4000.0)]
        segs = [
            Segment(c, 0.0, 0.0, WARM_UP_S),
            Segment(c, 0.0, -g.calib_s[0] * c.alpha_slide, 0.5),
        ]
        for s in g.calib_s:
            a = -s * c.alpha_slide
            segs += [Segment(c, segs[-1].alpha_end, a, 0.3), Segment(c, a, a, g.hold_s)]
        add("calib", [f"{model}"], [c], segs, 0.0)
        for kind in g.noise_types:
            for lvl in g.noise_levels:
                add("calib", [f"{model}"], [c], segs, lvl, kind=kind)


def _sign_jobs(g: Grid, curves: dict[Point, Curves], add: Callable[..., None]) -> None:
    """Single sign errors on a hold at a quarter of the sliding angle, then a ramp (E5)."""
    for mu in g.sign_mus:
        c = curves[Point("faithful", mu, 0.0, 4000.0)]
        a = -0.25 * c.alpha_slide
        segs = [
            Segment(c, 0.0, 0.0, WARM_UP_S),
            Segment(c, 0.0, a, 0.5),
            Segment(c, a, a, 3.0),
            Segment(c, a, -1.2 * c.alpha_slide, 1.5),
        ]
        for flip in g.sign_flips:
            add("sign", [f"mu={mu:g} {flip} sign"], [c], segs, 1.0, offsets=Offsets(flip=flip))


STEP_T = (3.5, 6.0)  # s, the friction steps of the tracking drive (check E6)


def _step_jobs(curves: dict[Point, Curves], add: Callable[..., None]) -> None:
    """1.0 -> 0.5 -> 1.0 at a slip angle that excites both surfaces (check E6)."""
    hi = curves[Point("faithful", 1.0, 0.0, 4000.0)]
    lo = curves[Point("faithful", 0.5, 0.0, 4000.0)]
    a = -0.4 * hi.alpha_slide
    segs = [
        Segment(hi, 0.0, 0.0, WARM_UP_S),
        Segment(hi, 0.0, a, 1.0),
        Segment(hi, a, a, STEP_T[0] - 1.0 - WARM_UP_S),
        Segment(lo, a, a, STEP_T[1] - STEP_T[0]),
        Segment(hi, a, a, 2.5),
    ]
    add("step", ["1.0 -> 0.5 -> 1.0"], [hi], segs, 1.0)


CAMBER_DEG = (2.0, -2.0)  # static camber of the false-alarm skid pads (check E5)


def scenario_jobs() -> list[Job]:
    """The existing scenarios (the demo's skid pad, the wet patch) for the false-alarm test,
    and the skid pad on a wheel with +-2 deg camber that the service is not told of (the
    transducer tilts with the wheel: Fy reads sin(camber) Fz, sim.faults)."""
    from tiremu.sim import scenarios
    from tiremu.sim.faults import SensorFaults, six_channel_sensors

    cfg = scenarios.ScenarioConfig(instrumented=("FR",))
    drives = [
        ("demo skid pad", scenarios.skid_pad(cfg, accel=0.7)),
        ("friction change", scenarios.friction_change(cfg)),
    ]
    for camber in CAMBER_DEG:
        cambered = scenarios.ScenarioConfig(
            instrumented=("FR",),
            sensors=six_channel_sensors(),
            faults={"FR": SensorFaults(camber_deg=camber)},
        )
        drives.append(
            (f"skid pad, camber {camber:+g} deg", scenarios.skid_pad(cambered, accel=0.7))
        )
    return [
        Job("scenario", (name,), (Point("faithful", 1.0),), (), 1.0, "new", frames=encode(result))
        for name, result in drives
    ]


def run_jobs(
    jobs: Sequence[Job],
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[Run]:
    """Execute the jobs, in a process pool when ``workers`` > 1; the runs in job order."""
    n = workers if workers is not None else min(2, os.cpu_count() or 1)
    if n <= 1:
        out: list[Run] = []
        for i, j in enumerate(jobs):
            out += execute(j)
            if progress is not None:
                progress(i + 1, len(jobs))
        return out
    with ProcessPoolExecutor(n, mp_context=get_context("fork")) as pool:
        results: list[Run] = []
        for i, r in enumerate(pool.map(execute, jobs)):
            results += r
            if progress is not None:
                progress(i + 1, len(jobs))
        return results


def finite(x: FloatArray) -> FloatArray:
    """The finite values of ``x``."""
    return np.asarray(x[np.isfinite(x)])


def p99(x: FloatArray) -> float:
    """99th percentile of |x| over its finite values (NaN when there are none)."""
    f = np.abs(finite(x))
    return float(np.percentile(f, 99)) if f.size else math.nan
