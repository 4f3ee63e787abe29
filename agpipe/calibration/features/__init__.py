"""What calibration derives from one run's streams (pure): motion features and regimes, body
attitude, measured power aligned with the motion, the driving track, the DEM under it, and
gap-aware time-series helpers."""
