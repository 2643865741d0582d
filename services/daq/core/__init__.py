"""The DAQ's pure core: calibration, 6-DOF reduction, channel health, line estimates,
spectra, tick accounting. No zenoh, no clock, no files."""
