"""tiremu's version: the package metadata, ``tiremu --version`` and every recording's."""

__version__ = "0.1.0"
