"""A straightforward per-element Python loop of the same model, for cross-checks and timing.

Same equations as sim.tread and sim.model (docs/model.md 2.3-2.8), written with scalars: one
operating point, rows and nodes in plain loops, lateral and longitudinal deflection.
"""

from __future__ import annotations

import math

import numpy as np

from tiremu.sim.errors import ConvergenceError
from tiremu.sim.options import ModelOptions, TireParams


def solve_point(
    alpha: float, tire: TireParams, opt: ModelOptions, kappa: float = 0.0
) -> tuple[float, float, float, int]:
    """(Fx, Fy, Mz, iterations) at one slip angle [rad] (Pacejka convention, docs/model.md 0)."""
    t = {k: float(np.asarray(getattr(tire, k))) for k in tire.__dataclass_fields__}
    n, shares = opt.n, opt.load_shares()
    state = [0.0, 0.0, 0.0]
    rigid = math.isinf(t["kcl"]) and math.isinf(t["kct"]) and math.isinf(t["c_bend"])
    for it in range(1, opt.max_iter + 1):
        fx_s, fy_s, mz_s = state
        y_m, c_s, c_c = fy_s / t["kcl"], mz_s / t["kct"], -fy_s / t["c_bend"]  # docs/model.md 2.8
        new = [0.0, 0.0, 0.0]
        for j, ratio in enumerate(opt.row_length_ratios):
            a_j, fz_j = ratio * t["a"], shares[j] * t["fz"]
            cp_j, y_j = t["c_p"] / opt.n_rows, opt.row_offsets[j] * t["b"]
            vcx = t["v_c"] * math.cos(alpha)  # docs/model.md 2.3
            vsx, vsy = -vcx * kappa, -t["v_c"] * math.sin(alpha)
            vr = vcx - vsx
            dx = 2.0 * a_j / n
            dt = dx / vr
            ex = ey = 0.0
            sliding = False
            for k in range(1, n + 1):
                x = a_j - k * dx
                xbar = x + 0.5 * dx
                vbx, vby = vsx, vsy - vr * (c_s + c_c * xbar)
                mu = t["mu0"] / (1.0 + opt.a_mu * math.hypot(vbx, vby))  # docs/model.md 2.6
                xi = x / a_j
                phi = float(opt.shape.base(xi)) + t["epsilon"] * float(opt.shape.skew(xi))
                q = fz_j / a_j * phi  # docs/model.md 2.4
                ex, ey = ex - vbx * dt, ey - vby * dt  # trial, docs/model.md 2.7
                mag = math.hypot(ex, ey)
                mu_s = opt.mu_static_ratio * mu
                limit = mu * q if sliding else mu_s * q
                sliding = cp_j * mag > limit
                if sliding:
                    ex, ey = ex * mu * q / (cp_j * mag), ey * mu * q / (cp_j * mag)
                w = 0.5 * dx if k == n else dx
                y_b = y_j + y_m + c_s * x + 0.5 * c_c * x * x
                new[0] += w * cp_j * ex
                new[1] += w * cp_j * ey
                new[2] += w * (x * cp_j * ey - y_b * cp_j * ex)
        res = abs(new[0] - fx_s) + abs(new[1] - fy_s) + abs(new[2] - mz_s) / t["a"]
        if rigid or res <= opt.rtol * abs(new[1]) + opt.atol:
            return new[0], new[1], new[2], it
        state = [s + opt.omega * (v - s) for s, v in zip(state, new, strict=True)]
    raise ConvergenceError(f"reference loop did not converge at alpha = {alpha!r}", 1, res)
