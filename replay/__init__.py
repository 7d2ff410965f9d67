"""replay: see README.md."""
