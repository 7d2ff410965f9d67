"""Service configs for tests: the reference DBC, chosen wheels, a python-can interface."""

from __future__ import annotations

from pathlib import Path


def config_text(
    wheels: tuple[str, ...] = ("FR",),
    interface: str = "virtual",
    channel: str = "test",
    extra: str = "",
) -> str:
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
timeout_ms = 20.0
signals = {{ fx = "Fx", fy = "Fy", fz = "Fz" }}
[wheels.{w}.inputs.moments]
message = "WFT_M_{w}"
timeout_ms = 20.0
signals = {{ mx = "Mx", my = "My", mz = "Mz" }}
[wheels.{w}.inputs.slip]
message = "SLIP_{w}"
timeout_ms = 40.0
signals = {{ speed = "Speed", vx = "Vx", vy = "Vy", alpha = "SlipAngle" }}
[wheels.{w}.inputs.pressure]
message = "PRES_{w}"
timeout_ms = 500.0
signals = {{ pressure = "Pressure" }}
"""
        )
    return "\n".join(parts)


def write_config(tmp_path: Path, **kwargs: object) -> Path:
    path = tmp_path / "tiremu.toml"
    path.write_text(config_text(**kwargs))  # type: ignore[arg-type]
    path.chmod(0o644)
    return path
