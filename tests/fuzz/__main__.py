"""``python -m tests.fuzz``: FUZZ_N damaged logs per format (default 200), every tool on
each; prints the seed (FUZZ_SEED, default random), every failing case and the table of
outcomes; exit 1 if any case failed (docs/fuzzing.md)."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from tests.fuzz import FAILURES, Case, formats, fuzz, limit_memory, table


def main() -> int:
    n = int(os.environ.get("FUZZ_N") or "200")
    seed = int(os.environ.get("FUZZ_SEED") or int.from_bytes(os.urandom(4), "little"))
    only = os.environ.get("FUZZ_FORMATS")
    fmts = tuple(only.split(",")) if only else formats()
    print(f"fuzz: seed {seed} (FUZZ_SEED={seed} repeats it), {n} cases per format", flush=True)
    limit_memory()

    log = open(os.environ["FUZZ_LOG"], "a") if os.environ.get("FUZZ_LOG") else None  # noqa: SIM115

    def report(case: Case) -> None:
        if log is not None:
            log.write(f"{case.fmt} {case.tool} {case.outcome}\n")
            log.flush()
        if case.outcome in FAILURES:
            print(f"{case.fmt} {case.tool} #{case.index} {case.damage}: {case.outcome}: "
                  f"{case.detail}", flush=True)  # fmt: skip

    with tempfile.TemporaryDirectory(prefix="tiremu-fuzz-") as tmp:
        cases = fuzz(n, seed, Path(tmp), fmts, report)
    print(table(cases))
    failed = sum(c.outcome in FAILURES for c in cases)
    print(f"fuzz: {len(cases)} cases, {failed} failed (seed {seed})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
