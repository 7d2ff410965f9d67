"""tiremu: real-time tire-road friction potential estimation from CAN-bus data."""

__version__ = "0.1.0"
