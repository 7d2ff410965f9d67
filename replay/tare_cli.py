"""``tiremu tare``: transducer offsets from a lifted-wheel stretch of a log, as a calibration.

    tiremu tare LOG --wheel FR --from 12 --to 20 -o cal.toml [--base old.toml]
                    [--config tiremu.toml | --dbc my.dbc ...] [--channels fx,mx,my,mz]

The frames of the wheel's force transducer are decoded exactly as the service decodes them
(daemon.inputs.InputDecoder: reserved codes and out-of-range values make a sample invalid,
the input's axis map is applied), by the role mapping of the service config (``--config``:
the wheel's inputs that carry fx ... mz), or from the DBC's ``WFT_F_<wheel>`` and
``WFT_M_<wheel>`` frames (signals Fx, Fy, Fz and Mx, My, Mz, ISO axes; default: the
reference DBC). The offsets are in the transducer's axes after the axis map, which is what
the calibration file's offsets are (docs/input-chain.md, step 2).

``--from`` and ``--to`` are seconds from the log's first frame. The samples come from
:mod:`replay.tare_log`, the math and the refusals from :mod:`estimator.tare`; every problem
is one UsageError line.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from tiremu.common.exit_codes import OK, UsageError
from tiremu.common.outputs import add_force_argument, check_output
from tiremu.dbc import dbc_path
from tiremu.replay.io import LogError
from tiremu.replay.tare_log import collect, config_inputs, reference_inputs, stretch_frames

if TYPE_CHECKING:
    from tiremu.estimator.calibration import WheelCalibration
    from tiremu.estimator.tare import Tare


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="CAN log (.log .asc .blf .trc .csv .mf4 .mcap)")
    parser.add_argument("--wheel", required=True, help="FL, FR, RL or RR")
    parser.add_argument(
        "--from", dest="t_from", type=float, required=True, help="start [s from the first frame]"
    )
    parser.add_argument("--to", dest="t_to", type=float, required=True, help="end [s]")
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--config", help="service config: decode by the wheel's role mapping")
    src.add_argument(
        "--dbc",
        nargs="+",
        type=dbc_path,
        help="DBC files with WFT_F_<wheel>, WFT_M_<wheel> (default and 'reference': tiremu's own)",
    )
    parser.add_argument(
        "--channels",
        help="tare only these (comma-separated, e.g. fx,mx,my,mz: allowed on the ground)",
    )
    parser.add_argument("--base", help="calibration to take every other value from")
    parser.add_argument("-o", "--output", required=True, help="calibration file to write")
    add_force_argument(parser)
    parser.add_argument("--log-channel", help="only frames of this log channel (e.g. can0)")
    parser.add_argument("--tolerant", action="store_true", help="skip damaged parts of the log")
    parser.add_argument("--max-fz", type=float, default=150.0, help="load check [N] (150)")
    parser.add_argument("--max-force-spread", type=float, default=50.0, help="[N] (50)")
    parser.add_argument("--max-moment-spread", type=float, default=5.0, help="[Nm] (5)")


def _channels(text: str | None) -> tuple[str, ...]:
    from tiremu.estimator.chain import CHANNELS

    if text is None:
        return CHANNELS
    names = tuple(dict.fromkeys(c.strip().lower() for c in text.split(",") if c.strip()))
    bad = [c for c in names if c not in CHANNELS]
    if bad or not names:
        raise UsageError(f"--channels {text!r}: expected names among {', '.join(CHANNELS)}")
    return names


def _notes(result: Tare, base_name: str | None) -> dict[str, str]:
    from tiremu.estimator.tare import OFFSET_KEYS

    notes = {}
    for q, key in OFFSET_KEYS.items():
        c = result.channels.get(q)
        if c is not None:
            notes[key] = (
                f"tared: spread {c.spread:.4g} {c.unit}, n = {c.samples}, "
                f"standard error {c.stderr:.2g} {c.unit}"
            )
        else:
            notes[key] = f"not tared: from {base_name}" if base_name else "not tared (neutral)"
    return notes


def run(args: argparse.Namespace) -> int:
    from tiremu.dbc import WHEELS
    from tiremu.estimator.calibration import Calibration, load_calibration, parse_calibration
    from tiremu.estimator.tare import (
        TareLimits,
        TareRefusedError,
        calibration_toml,
        neutral_wheel,
        tare,
    )

    sources = [args.log, args.base, args.config, *(args.dbc or [])]
    check_output(Path(args.output), [Path(p) for p in sources if p], force=args.force)
    wheel = args.wheel.upper()
    if wheel not in WHEELS:
        raise UsageError(f"--wheel {args.wheel!r}: expected one of {', '.join(WHEELS)}")
    if not (args.t_from >= 0.0 and args.t_to > args.t_from):
        raise UsageError(f"need 0 <= --from < --to, got {args.t_from:g} and {args.t_to:g}")
    channels = _channels(args.channels)
    try:
        limits = TareLimits(args.max_fz, args.max_force_spread, args.max_moment_spread)
    except ValueError as err:
        raise UsageError(str(err)) from None
    base = None
    if args.base:
        try:
            base = load_calibration(args.base, required=(wheel,))
        except OSError as err:
            raise UsageError(f"{args.base}: {err.strerror}") from None
        except ValueError as err:
            raise UsageError(str(err)) from None
    if not Path(args.log).is_file():
        raise UsageError(f"{args.log}: no such file")
    try:
        if args.config:
            inputs = config_inputs(Path(args.config), wheel)
        else:
            inputs = reference_inputs(wheel, [Path(p) for p in args.dbc] if args.dbc else None)
    except ValueError as err:
        raise UsageError(str(err)) from None
    samples = stretch_frames(args.log, args.t_from, args.t_to, args.log_channel, args.tolerant)
    try:
        values, dropped = collect(samples, inputs)
    except LogError as err:
        raise UsageError(str(err)) from None
    except (OSError, ValueError) as err:
        raise UsageError(f"{args.log}: {err}") from None
    stretch = f"{args.log} [{args.t_from:g}, {args.t_to:g}] s"
    missing = [q for q in (*channels, "fz") if not values[q]]
    if missing:
        frames = ", ".join(c.message for c, _ in inputs)
        raise UsageError(
            f"{stretch}: no valid {', '.join(dict.fromkeys(missing))} samples "
            f"({frames} frames; dropped: {dropped})"
        )
    try:
        result = tare(values, channels, limits)
    except TareRefusedError as err:
        raise UsageError(f"refusing {stretch}: {err}") from None

    wc = base.wheel(wheel) if base else neutral_wheel()
    try:
        wc = replace(wc, offsets=result.offsets(wc.offsets))
    except ValueError as err:
        raise UsageError(f"{stretch}: {err}") from None
    wheels = dict(base.wheels) if base else {}
    wheels[wheel] = wc
    ordered: dict[str, WheelCalibration] = {w: wheels[w] for w in WHEELS if w in wheels}
    source = f"base {args.base}" if args.base else "neutral defaults (camber, lever, mounting, r_l)"
    description = base.description if base else ""
    cal = Calibration(ordered, description=description or f"{wheel} tared from {args.log}")
    text = calibration_toml(
        cal,
        notes={wheel: _notes(result, args.base)},
        header=[
            f"tiremu tare: {wheel} offsets ({', '.join(channels)}) from {stretch}",
            f"other values: {source}",
        ],
    )
    parse_calibration(tomllib.loads(text), required=(wheel,), source=args.output)  # round trip
    try:
        Path(args.output).write_text(text)
    except OSError as err:
        raise UsageError(f"cannot write {args.output}: {err.strerror}") from None
    for c in result.channels.values():
        print(
            f"{wheel} {c.channel}: offset {c.offset:+.4g} {c.unit}, spread {c.spread:.3g} "
            f"{c.unit}, n = {c.samples}, standard error {c.stderr:.2g} {c.unit}"
        )
    if dropped != "nothing":
        print(f"dropped in the stretch: {dropped}", file=sys.stderr)
    if "mx" in channels and abs(result.mean_fz) > limits.fz_max_n:
        print(
            f"note: on the ground Mx reads the spin-axis lever times the load "
            f"(mean Fz {result.mean_fz:.0f} N); its tare absorbs it",
            file=sys.stderr,
        )
    print(f"wrote {args.output}")
    return OK
