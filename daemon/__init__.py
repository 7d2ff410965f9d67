"""daemon: see README.md."""
