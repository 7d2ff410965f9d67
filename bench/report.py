"""Write one benchmark's section of BENCHMARKS.md, between its own markers, keeping the rest.

Sections are kept in a fixed order (:data:`ORDER`; the machine/versions header first), so
rewriting one section, or adding a new one, never moves the others around.
"""

from __future__ import annotations

import os
import platform
import re
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"
TITLE = "# Benchmarks\n"
# The order of the sections in BENCHMARKS.md; names not listed go after these.
ORDER = (
    "header",
    "estimator",
    "treadsim",
    "decode",
    "decode-compare",
    "replay",
    "daemon",
    "daemon-core",
    "vm",
    "batch",
    "limits",
)
_SECTION = re.compile(r"<!-- bench:(?P<name>[\w.-]+) -->\n.*?<!-- /bench:(?P=name) -->", re.S)


def nice_prefix() -> str:
    """The ``nice -n N`` that this process runs under, for a command line in a report."""
    niceness = os.nice(0)
    return f"nice -n {niceness} " if niceness else ""


def machine_line() -> str:
    """The machine and versions that a result was measured on."""
    import numpy
    import scipy

    return (
        f"{platform.machine()}, {platform.processor() or 'cpu'}, Python "
        f"{platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}"
    )


def _rank(name: str, seen: list[str]) -> tuple[int, int]:
    return (ORDER.index(name), 0) if name in ORDER else (len(ORDER), seen.index(name))


def update_section(name: str, body: str, path: Path = BENCHMARKS) -> None:
    """Replace (or add) the section marked ``<!-- bench:name -->``, sections in ORDER."""
    block = f"<!-- bench:{name} -->\n{body.rstrip()}\n<!-- /bench:{name} -->"
    text = path.read_text() if path.exists() else TITLE
    sections = {m["name"]: m[0] for m in _SECTION.finditer(text)}
    first = _SECTION.search(text)
    preamble = (text[: first.start()] if first else text).rstrip() or TITLE.rstrip()
    sections[name] = block
    seen = list(sections)
    names = sorted(sections, key=lambda n: _rank(n, seen))
    path.write_text(preamble + "\n\n" + "\n\n".join(sections[n] for n in names) + "\n")
