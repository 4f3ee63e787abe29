"""agpipe.planning."""
