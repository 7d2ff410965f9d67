"""Steady-state TreadSim: the self-consistent carcass iteration and its outputs (docs/model.md 2.8,
2.9).

Option A (lumped carcass, docs/model.md 2.8), from the relaxed previous iterate (Fx, Fy, Mz):

    y_m = Fy / KCL,   c_s = Mz / KCT,   c_c = -Fy / c_bend

Each iteration is a tread pass (sim.tread) followed by the relaxed update
F <- F + omega (F_pass - F). A point has converged when

    |dFy| + |dMz| / a + |dFx| <= rtol |Fy_pass| + atol,    dF = F_pass - F

and a point with a rigid carcass (KCL = KCT = c_bend = inf) after its first pass.
Converged points leave the active set, so the work shrinks as the sweep settles.

Option B (``ModelOptions.ring``, docs/combined-slip.md): the belt line is the ring beam's
response to the relaxed node loads of the previous passes (sim.ring), relaxed as
F <- F + omega (F_pass - F) like the totals; the convergence test is the same.
Sign convention: Pacejka's (docs/model.md 0), alpha > 0 gives Fy > 0 and Mz < 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tiremu.sim.errors import ConvergenceError, ParameterError
from tiremu.sim.options import ModelOptions, TireParams
from tiremu.sim.ring import RingBelt
from tiremu.sim.tread import Belt, Patch, Record, node_coordinates, tread_pass

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NodeState:
    """Per-node values of the converged pass, shape (..., R, n + 1) (docs/model.md 2.7, 2.9)."""

    x: FloatArray  # m, node position (leading edge x = a_j)
    e_x: FloatArray  # m, tread deflection (tip - base)
    e_y: FloatArray
    p_x: FloatArray  # N/m, force per unit length on the tyre from the road
    p_y: FloatArray
    q: FloatArray  # N/m, vertical line load
    mu: FloatArray  # friction coefficient at the base speed
    sliding: NDArray[np.bool_]
    v_g: FloatArray  # m/s, tip sliding speed
    y_b: FloatArray  # m, belt (base) line including the row offset


@dataclass(frozen=True)
class SteadyState:
    """Outputs per operating point (docs/model.md 2.9); arrays have the shape of ``alpha``."""

    alpha: FloatArray  # rad (Pacejka convention)
    fx: FloatArray  # N
    fy: FloatArray  # N
    mz: FloatArray  # Nm
    trail: FloatArray  # m, t = -Mz / Fy (NaN where Fy = 0)
    x_pa: FloatArray  # t / a
    lam: FloatArray  # adhesion fraction lambda_TS (first sliding node, interpolated)
    sliding_fraction: FloatArray  # share of the patch length that slides
    mu_b: FloatArray  # load-weighted mean of mu(|V_b|) over the patch
    iterations: NDArray[np.int64]
    residual: FloatArray  # final (|dFy| + |dMz|/a + |dFx|) / |Fy|
    y_m: FloatArray  # m, belt state (docs/model.md 2.8)
    c_s: FloatArray  # rad
    c_c: FloatArray  # 1/m
    nodes: NodeState | None = None


def _col(z: FloatArray) -> FloatArray:
    """A flat per-point array as a column (M, 1)."""
    return z.reshape(-1, 1)


def build_patch(
    alpha: FloatArray, kappa: FloatArray, v: dict[str, FloatArray], opt: ModelOptions
) -> Patch:
    """Row geometry per point: a_j = r_j a, Fz_j by load share, c_pj = c_p / R (docs/model.md
    2.2)."""
    ratios = np.asarray(opt.row_length_ratios)
    offsets = np.asarray(opt.row_offsets)
    return Patch(
        alpha=_col(alpha),
        kappa=_col(kappa),
        v_c=_col(v["v_c"]),
        mu0=_col(v["mu0"]),
        epsilon=_col(v["epsilon"]),
        a_j=_col(v["a"]) * ratios,
        fz_j=_col(v["fz"]) * opt.load_shares(),
        cp_j=np.broadcast_to(_col(v["c_p"]) / opt.n_rows, (alpha.size, opt.n_rows)).copy(),
        y_j=_col(v["b"]) * offsets,
    )


def _belt(fx: FloatArray, fy: FloatArray, mz: FloatArray, v: dict[str, FloatArray]) -> Belt:
    # Option A (docs/model.md 2.8), all initial offsets zero (no camber, no ply-steer)
    return Belt(y_m=_col(fy / v["kcl"]), c_s=_col(mz / v["kct"]), c_c=_col(-fy / v["c_bend"] + 0.0))


def _empty_record(n: int, m: int, r: int) -> Record:
    z = [np.zeros((n + 1, m, r)) for _ in range(6)]
    return Record(z[0], z[1], z[2], z[3], z[4], np.zeros((n + 1, m, r), dtype=bool), z[5])


def solve(
    alpha: ArrayLike,
    tire: TireParams,
    options: ModelOptions | None = None,
    *,
    kappa: ArrayLike = 0.0,
    nodes: bool = False,
) -> SteadyState:
    """Steady-state forces at slip angles ``alpha`` [rad] for the tyre state ``tire``.

    All operating points are solved together; raises ConvergenceError if any point does not
    reach the tolerance within ``options.max_iter`` iterations.
    """
    opt = options or ModelOptions()
    alpha_a = np.asarray(alpha, dtype=np.float64)
    shape = np.broadcast_shapes(alpha_a.shape, np.shape(kappa), *_field_shapes(tire))
    al = np.broadcast_to(alpha_a, shape).reshape(-1)
    ka = np.broadcast_to(np.asarray(kappa, dtype=np.float64), shape).reshape(-1)
    if not np.all(np.abs(al) < 0.5 * np.pi):
        raise ParameterError("slip angles must satisfy |alpha| < 90 deg")
    if not np.all(ka > -1.0):
        raise ParameterError("longitudinal slip must satisfy kappa > -1")
    v = tire.arrays(shape)
    patch = build_patch(al, ka, v, opt)
    m = al.size
    state = np.zeros((3, m))  # relaxed (Fx, Fy, Mz)
    final = np.zeros((3, m))  # belt line (y_m, c_s, c_c) of the converged pass
    iterations = np.zeros(m, dtype=np.int64)
    residual = np.full(m, np.nan)
    ring = None if opt.ring is None else RingBelt(opt.ring, v["a"], v["kcl"], opt.n)
    loads = np.zeros((m, opt.n + 1))  # relaxed ring node loads (Option B only)
    rigid = np.isinf(v["kcl"])
    if ring is None:
        rigid &= np.isinf(v["kct"]) & np.isinf(v["c_bend"])
    active = np.arange(m)
    for it in range(1, opt.max_iter + 1):
        sub = {k: x[active] for k, x in v.items()}
        fx_s, fy_s, mz_s = state[:, active]
        rec = None if ring is None else _empty_record(opt.n, active.size, opt.n_rows)
        if ring is None:
            belt = _belt(fx_s, fy_s, mz_s, sub)
        else:
            belt = Belt(*(_col(c) for c in ring.belt_line(loads[active], active)))
        sub_patch = patch.take(active)
        new = np.array(tread_pass(sub_patch, belt, opt, record=rec))
        diff = new - state[:, active]
        res = np.abs(diff[0]) + np.abs(diff[1]) + np.abs(diff[2]) / sub["a"]
        done = (res <= opt.rtol * np.abs(new[1]) + opt.atol) | rigid[active]
        iterations[active] = it
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(new[1] != 0.0, res / np.abs(new[1]), res)
            residual[active] = np.where(rigid[active], 0.0, rel)
        final[:, active[done]] = np.array([belt.y_m[done, 0], belt.c_s[done, 0], belt.c_c[done, 0]])
        state[:, active] = state[:, active] + opt.omega * diff
        if ring is not None and rec is not None:
            passed = ring.node_loads(rec.e_y, sub_patch.cp_j, active)
            loads[active] += opt.omega * (passed - loads[active])
        active = active[~done]
        if active.size == 0:
            break
    if active.size:
        worst = float(np.nanmax(residual[active]))
        raise ConvergenceError(
            f"carcass iteration did not converge at {active.size} of {m} operating points "
            f"within {opt.max_iter} iterations (worst relative residual {worst:.2e})",
            int(active.size),
            worst,
        )
    return _outputs(al, patch, v, final, iterations, residual, opt, shape, nodes)


def _field_shapes(tire: TireParams) -> list[tuple[int, ...]]:
    return [np.shape(getattr(tire, f)) for f in tire.__dataclass_fields__]


def _outputs(
    al: FloatArray,
    patch: Patch,
    v: dict[str, FloatArray],
    final: FloatArray,
    iterations: NDArray[np.int64],
    residual: FloatArray,
    opt: ModelOptions,
    shape: tuple[int, ...],
    want_nodes: bool,
) -> SteadyState:
    """Re-run the converged pass with recording and derive the outputs of docs/model.md 2.9."""
    n, m, r = opt.n, al.size, opt.n_rows
    rec = _empty_record(n, m, r)
    belt = Belt(_col(final[0]), _col(final[1]), _col(final[2]))
    fx, fy, mz = tread_pass(patch, belt, opt, record=rec)
    xi, wt = node_coordinates(n)
    lam_rows = _adhesion_fraction(rec, n)
    length = patch.a_j.sum(axis=1)
    lam = (patch.a_j * lam_rows).sum(axis=1) / length
    dx = 2.0 * patch.a_j / n
    # each step k = 1..n stands for the interval [x_k, x_k-1] of length dx
    slide_len = (dx * rec.sliding[1:].sum(axis=0)).sum(axis=1)
    wq = wt[:, None, None] * dx * rec.q
    mu_b = (wq * rec.mu).sum(axis=(0, 2)) / wq.sum(axis=(0, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        trail = np.where(fy != 0.0, -mz / fy, np.nan)

    def out(z: FloatArray) -> FloatArray:
        return np.asarray(z).reshape(shape)

    node_state = _node_state(rec, patch, belt, xi, shape) if want_nodes else None
    return SteadyState(
        alpha=out(al),
        fx=out(fx),
        fy=out(fy),
        mz=out(mz),
        trail=out(trail),
        x_pa=out(trail / v["a"]),
        lam=out(lam),
        sliding_fraction=out(slide_len / (2.0 * length)),
        mu_b=out(mu_b),
        iterations=iterations.reshape(shape),
        residual=out(residual),
        y_m=out(belt.y_m),
        c_s=out(belt.c_s),
        c_c=out(belt.c_c),
        nodes=node_state,
    )


def _adhesion_fraction(rec: Record, n: int) -> FloatArray:
    """lambda_TS per row: first sliding node from the leading edge / n (docs/model.md 2.9).

    The crossing of the adhesion margin between the last adhering node and the first
    sliding one is interpolated linearly; no sliding node gives 1.
    """
    any_slide = rec.sliding.any(axis=0)
    ks = np.argmax(rec.sliding, axis=0)
    ks = np.where(any_slide, ks, 1)
    g_prev = np.take_along_axis(rec.margin, (ks - 1)[None], axis=0)[0]
    g_k = np.take_along_axis(rec.margin, ks[None], axis=0)[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.clip(np.where(g_k > g_prev, g_prev / (g_prev - g_k), 0.0), 0.0, 1.0)
    return np.where(any_slide, (ks - 1 + frac) / n, 1.0)


def _node_state(
    rec: Record, p: Patch, belt: Belt, xi: FloatArray, shape: tuple[int, ...]
) -> NodeState:
    # (n+1, M, R) -> (..., R, n+1)
    x = xi[:, None, None] * p.a_j[None]
    y_b = p.y_j[None] + belt.y_m[None] + belt.c_s[None] * x + 0.5 * belt.c_c[None] * x * x
    cp = p.cp_j[None]

    def move(z: NDArray[Any]) -> NDArray[Any]:
        return np.moveaxis(z, 0, -1).reshape(*shape, *z.shape[2:], z.shape[0])

    return NodeState(
        x=move(x),
        e_x=move(rec.e_x),
        e_y=move(rec.e_y),
        p_x=move(cp * rec.e_x),
        p_y=move(cp * rec.e_y),
        q=move(rec.q),
        mu=move(rec.mu),
        sliding=move(rec.sliding),
        v_g=move(rec.v_g),
        y_b=move(y_b),
    )
