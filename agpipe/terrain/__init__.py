"""agpipe.terrain."""
