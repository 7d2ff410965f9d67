"""Assembling the service from a config: buses, core, recorder."""

from __future__ import annotations

from pathlib import Path

from tiremu.daemon.config import ServiceConfig
from tiremu.daemon.service import Service


def build_service(config: ServiceConfig, record_dir: Path | None = None) -> Service:
    """A :class:`Service` for ``config``, recording to MCAP when asked (or configured)."""
    recorder = None
    directory = record_dir or (config.recording.directory if config.recording.enabled else None)
    if directory is not None:
        from tiremu.daemon.recording import Recorder

        dbc_files = sorted({p for bus in config.buses.values() for p in bus.dbc_files})
        calibration = [config.calibration_file] if config.calibration_file else []
        attachments = [config.source, *dbc_files, *calibration]
        tire_state = {
            w.position: {
                "nominal_pressure_bar": w.nominal_pressure_bar,
                "wear": w.contact.wear,
                "contact": w.contact.source,
            }
            for w in config.wheels
        }
        directory.mkdir(parents=True, exist_ok=True)
        recorder = Recorder(
            directory,
            attachments=attachments,
            tire_state=tire_state,
            rotate_bytes=config.recording.max_bytes,
            rotate_seconds=config.recording.max_seconds,
            quota_bytes=config.recording.quota_bytes,
            queue_size=config.recording.queue_size,
        )
        recorder.start()
    return Service(config, recorder=recorder)
