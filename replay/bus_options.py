"""python-can's bus options for every command that opens a bus: one place, one behaviour.

:func:`add_bus_arguments` adds python-can's own options (``can.cli.add_bus_arguments``:
``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, ``--fd``, ``--data-bitrate``,
``--timing``, ``--bus-kwargs``, ``--filter``) and says in ``--help`` what is used when one is
not given. Where an option is not given, python-can's configuration (its config file,
``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``/``CAN_CONFIG``) applies, and after it the
command's default. :func:`bus_settings` gives the keyword arguments the one opener
(daemon.bus.open_bus) opens the bus with.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any, Final

import can.cli
import can.util

__all__ = ["add_bus_arguments", "bus_settings"]

GROUP_TITLE: Final = "bus (python-can options)"
_KEYS: Final = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing")


def python_can_config() -> dict[str, Any]:
    """python-can's defaults from its config file and environment (environment wins)."""
    config: dict[str, Any] = {}
    try:
        config.update(can.util.load_file_config())
        config.update(can.util.load_environment_config())
    except Exception:  # a broken python-can config: python-can itself says so on open
        return {}
    return config


def _used(
    default_interface: str | None, default_channel: str | None
) -> tuple[str | None, str | None]:
    pc = python_can_config()
    return pc.get("interface", default_interface), pc.get("channel", default_channel)


def add_bus_arguments(
    parser: argparse.ArgumentParser,
    *,
    interface: str | None,
    channel: str | None,
    channel_note: str = "",
) -> None:
    """python-can's bus options on ``parser``; ``interface``/``channel`` are the command's
    defaults (``None``: none), shown in ``--help`` with python-can's configuration applied."""
    can.cli.add_bus_arguments(parser, filter_arg=True, group_title=GROUP_TITLE)
    parser.set_defaults(_bus_defaults=(interface, channel))
    used_if, used_ch = _used(interface, channel)
    for group in parser._action_groups:
        if group.title == GROUP_TITLE:
            group.description = (
                f"Not given: python-can's config file or CAN_INTERFACE/CAN_CHANNEL, else the "
                f"command's default. Now used: interface {used_if or '(none)'}, channel "
                f"{used_ch or channel_note or '(none)'}."
            )


def bus_settings(
    args: argparse.Namespace, defaults: Mapping[str, str | None] | None = None
) -> dict[str, Any]:
    """The keyword arguments for ``can.Bus`` (command line > python-can config > defaults).

    ``defaults`` (``interface``, ``channel``) replace the command's defaults given to
    :func:`add_bus_arguments` (e.g. from a service config). Filters (``--filter``) come as
    ``can_filters``, ``--bus-kwargs`` are merged in.
    """
    default_if, default_ch = getattr(args, "_bus_defaults", (None, None))
    given = defaults or {}
    used_if, used_ch = _used(
        given.get("interface") or default_if, given.get("channel") or default_ch
    )
    settings: dict[str, Any] = {}
    if used_if is not None:
        settings["interface"] = used_if
    if used_ch is not None:
        settings["channel"] = used_ch
    for key in (*_KEYS, "can_filters"):
        if key in args:
            settings[key] = getattr(args, key)
    if "bus_kwargs" in args:
        settings.update(args.bus_kwargs)
    return settings
