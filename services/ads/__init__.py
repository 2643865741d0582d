"""`microvib-ads`: the emulated PLC as an ADS device (AMS/TCP, port 851)."""
