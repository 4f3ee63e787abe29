"""Fleets (pure): per-run hover power, payload configurations, per-run facts and proxies."""
