"""tiremu: real-time tire-road friction potential estimation from CAN-bus data."""
