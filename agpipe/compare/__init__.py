"""agpipe.compare."""
