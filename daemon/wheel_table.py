"""The wheels' part of a run's first stage for every wheel at once: which inputs each wheel
requires, and from the inputs' deadlines and values (daemon.input_state) each wheel's
restarts, validity, role values, slip angle and ``t_info`` at every tick, as a few numpy
calls over (wheels, inputs, ticks) whatever the number of wheels and inputs
(docs/can-interface.md section 3). WheelProcessor.begun takes a wheel's part on from there.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tiremu.daemon.input_state import RunTicks, RunValues
from tiremu.daemon.wheel import BEGIN_ROLES, WheelProcessor, WheelRun, role_values

BoolArray = NDArray[np.bool_]
_NO_TIME = np.iinfo(np.int64).max
_ALPHA = BEGIN_ROLES.index("alpha")


class WheelTable:
    """The wheels' inputs as matrices over the core's inputs (their order: the wheels',
    each wheel's in config order; one more column: no input, which never has a value)."""

    def __init__(self, wheels: list[WheelProcessor]) -> None:
        count = sum(len(w.inputs) for w in wheels)
        self.count = count
        shape = (len(wheels), count)
        self.required, self.wft, self.slip = (np.zeros(shape, np.bool_) for _ in range(3))
        self.optional = np.zeros(count, np.bool_)
        self.wheel_of = np.zeros(count, np.intp)
        self.rows: list[NDArray[np.intp]] = []  # per wheel: its inputs' rows, then no input
        self.delay = np.array([w.group_delay_ns for w in wheels], dtype=np.int64)
        self.first = np.full((len(wheels), len(BEGIN_ROLES)), count)
        self.column = np.zeros((len(wheels), len(BEGIN_ROLES)), np.intp)
        self.more: list[tuple[tuple[int, int], int, int]] = []  # ((wheel, role), input, column)
        start = 0
        for w, wheel in enumerate(wheels):
            stop = start + len(wheel.inputs)
            self.rows.append(np.array([*range(start, stop), count], np.intp))
            self.wheel_of[start:stop] = w
            for k, i in enumerate(wheel.inputs):
                self.required[w, start + k] = i.config.required
                self.optional[start + k] = not i.config.required
            self.wft[w, [start + k for k in wheel.wft_at]] = True
            self.slip[w, [start + k for k in wheel.slip_at]] = True
            first, column, more = wheel.plan(BEGIN_ROLES)
            none = len(wheel.inputs)
            self.first[w] = [count if k == none else start + k for k in first]
            self.column[w] = column
            self.more += [((w, r), start + k, c) for r, k, c in more]
            start = stop

    def restarts(self, timed_out: BoolArray) -> BoolArray:
        """Per input (inputs, T): the ticks at which a required input of its wheel timed
        out, where the wheel's filters restart and its values are dropped (section 3)."""
        per_wheel: BoolArray = np.asarray((self.required[:, :, None] & timed_out[None]).any(axis=1))
        return np.asarray(per_wheel[self.wheel_of])

    def dropped(self, timed_out: BoolArray, restart: BoolArray) -> BoolArray:
        """Per input, the ticks at which its value is dropped: a restart, and an optional
        input's timeout (it falls back to its nominal value)."""
        return restart | (self.optional[:, None] & timed_out)

    def runs(self, ticks: RunTicks, values: RunValues) -> list[WheelRun]:
        """Each wheel's part of the run's first stage (see the module docstring)."""
        timed_out, invalid = ticks.timed_out, ticks.invalid
        n = timed_out.shape[1]
        healthy = ~(timed_out | invalid)
        required = self.required[:, :, None]
        req_timeout = (required & timed_out[None]).any(axis=1)
        req_invalid = (required & invalid[None]).any(axis=1)
        all_healthy = ~(required & ~healthy[None]).any(axis=1)
        has = values.has
        # (wheels, roles, T): each role's value, from the first of its inputs that has one
        found, roles = role_values(has, values.values, has, self.first, self.column, self.more)
        has_raw = all_healthy & found[:, : len(BEGIN_ROLES) - 2].all(axis=1)
        settled = has_raw & ~(required & ~values.settled[:-1][None]).any(axis=1)
        times = np.where(required, values.t_ns[:-1][None], _NO_TIME).min(axis=1)
        t_info = times - self.delay[:, None]
        none = np.zeros((1, n), np.bool_)
        healthy_all = np.concatenate([healthy, none])
        invalid_all = np.concatenate([invalid, none])
        # the slip-angle field: the first input with the slip angle alone, as it is
        s, c = self.first[:, _ALPHA], self.column[:, _ALPHA]
        code = np.where(invalid_all[s], 2, np.where(has[s] & healthy_all[s], 0, 1))
        angle = values.values[s, :, c]
        wft = ~(self.wft[:, :, None] & ~healthy[None]).any(axis=1)
        slip = ~(self.slip[:, :, None] & ~healthy[None]).any(axis=1)
        each = (all_healthy, found[:, -2], found[:, -1], has_raw, settled, req_timeout)
        # (flags, wheels, T): one conversion for every wheel
        flags = np.array([*each, req_invalid, wft, slip]).tolist()
        roles_at = roles.transpose(0, 2, 1).tolist()  # (wheels, T, roles)
        times_at, angles, codes = t_info.tolist(), angle.tolist(), code.tolist()
        healthy_w, pressure, camber, raw, ok, timeout, invalid_w, wft_w, slip_w = flags
        return [
            WheelRun(
                (rows, healthy_all, has, values.values),
                healthy_w[w],
                roles_at[w],
                pressure[w],
                camber[w],
                raw[w],
                ok[w],
                timeout[w],
                invalid_w[w],
                wft_w[w],
                slip_w[w],
                times_at[w],
                angles[w],
                codes[w],
            )
            for w, rows in enumerate(self.rows)
        ]
