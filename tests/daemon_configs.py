"""Service configs for tests: the reference DBC, chosen wheels, a python-can interface."""

from __future__ import annotations

from pathlib import Path


def config_text(
    wheels: tuple[str, ...] = ("FR",),
    interface: str = "virtual",
    channel: str = "test",
    extra: str = "",
    timeouts_ms: tuple[float, float, float, float] = (20.0, 20.0, 40.0, 500.0),
) -> str:
    """A config for ``wheels``; ``timeouts_ms`` = forces, moments, slip, pressure deadlines
    (threaded tests on a loaded machine use looser ones than the deterministic core tests)."""
    t_f, t_m, t_s, t_p = timeouts_ms
    parts = [
        f'[buses.meas]\ninterface = "{interface}"\nchannel = "{channel}"\n',
        extra,
    ]
    for w in wheels:
        parts.append(
            f"""
[wheels.{w}]
[wheels.{w}.inputs.forces]
message = "WFT_F_{w}"
timeout_ms = {t_f}
signals = {{ fx = "Fx", fy = "Fy", fz = "Fz" }}
[wheels.{w}.inputs.moments]
message = "WFT_M_{w}"
timeout_ms = {t_m}
signals = {{ mx = "Mx", my = "My", mz = "Mz" }}
[wheels.{w}.inputs.slip]
message = "SLIP_{w}"
timeout_ms = {t_s}
signals = {{ speed = "Speed", vx = "Vx", vy = "Vy", alpha = "SlipAngle" }}
[wheels.{w}.inputs.pressure]
message = "PRES_{w}"
timeout_ms = {t_p}
signals = {{ pressure = "Pressure" }}
"""
        )
    return "\n".join(parts)


def write_config(tmp_path: Path, **kwargs: object) -> Path:
    path = tmp_path / "tiremu.toml"
    path.write_text(config_text(**kwargs))  # type: ignore[arg-type]
    path.chmod(0o644)
    return path
