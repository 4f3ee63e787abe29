"""agpipe.logs."""
