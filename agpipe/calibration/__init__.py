"""agpipe.calibration."""
