"""The integer time base: times are int nanoseconds (docs/can-interface.md section 1)."""

NS = 1_000_000_000  # nanoseconds per second
