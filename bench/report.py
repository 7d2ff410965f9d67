"""Write one benchmark's section of BENCHMARKS.md, between its own markers, keeping the rest."""

from __future__ import annotations

import platform
import re
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"
HEADER = (
    "# Benchmarks\n\nEach section is rewritten by the command it names; numbers from one run.\n"
)


def machine_line() -> str:
    """The machine and versions that a result was measured on."""
    import numpy
    import scipy

    return (
        f"{platform.machine()}, {platform.processor() or 'cpu'}, Python "
        f"{platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}"
    )


def update_section(name: str, body: str, path: Path = BENCHMARKS) -> None:
    """Replace (or append) the section marked ``<!-- bench:name -->``."""
    start, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    text = path.read_text() if path.exists() else HEADER
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
    text = (
        pattern.sub(lambda _: block, text)
        if pattern.search(text)
        else text.rstrip() + "\n\n" + block + "\n"
    )
    path.write_text(text)
