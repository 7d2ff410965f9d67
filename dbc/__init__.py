"""The reference CAN matrix of tiremu (dbc/tiremu.dbc) and its default IDs.

Importing this package is cheap: cantools and importlib.resources are imported only when
used.
"""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:
    from collections.abc import Mapping

    from cantools.database.can import Database

WHEELS: Final = ("FL", "FR", "RL", "RR")
"""Wheel positions; a wheel's index in this tuple is added to its frames' base IDs."""

_BASE_IDS: Final = {"WFT_F": 0x100, "WFT_M": 0x108, "WFT_S": 0x110, "SLIP": 0x120, "PRES": 0x130}
_EST_BASE_ID: Final = 0x300

STATUS_FRAME_ID: Final = 0x310
"""ID of the service status frame."""

EST_FRAME_IDS: Final[Mapping[str, int]] = MappingProxyType(
    {w: _EST_BASE_ID + i for i, w in enumerate(WHEELS)}
)
"""ID of each wheel's estimate frame, by wheel position."""

FRAME_IDS: Final[Mapping[str, int]] = MappingProxyType(
    {f"{kind}_{w}": base + i for kind, base in _BASE_IDS.items() for i, w in enumerate(WHEELS)}
    | {f"EST_{w}": fid for w, fid in EST_FRAME_IDS.items()}
    | {"STATUS": STATUS_FRAME_ID}
)
"""ID of every frame of the reference matrix, by frame name."""

EST_DATA_IDS: Final[Mapping[str, int]] = EST_FRAME_IDS
"""Default E2E Data ID of each wheel's estimate frame (equal to its frame ID)."""

STATUS_DATA_ID: Final = STATUS_FRAME_ID
"""Default E2E Data ID of the status frame (equal to its frame ID)."""

_DBC_NAME: Final = "tiremu.dbc"

REFERENCE: Final = "reference"
"""The name of the reference DBC in a config's ``dbc`` list and after ``--dbc``
(``./reference`` names a file of that name)."""


def reference_dbc_path() -> Path:
    """Path of the reference DBC shipped in this package (also from an installed wheel)."""
    from importlib.resources import files

    return Path(str(files(__name__).joinpath(_DBC_NAME)))


def dbc_path(name: str) -> Path:
    """The DBC file ``name`` stands for: :data:`REFERENCE` is the shipped one, any other
    name a path (an argparse ``type`` for ``--dbc``)."""
    return reference_dbc_path() if name == REFERENCE else Path(name)


def load_reference() -> Database:
    """Load the reference DBC through the one loader (dbc.load: strict, overlapping or
    oversized signals fail)."""
    from tiremu.dbc.load import load_dbc_files

    return load_dbc_files([reference_dbc_path()])
