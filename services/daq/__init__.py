"""microvib daq service."""
