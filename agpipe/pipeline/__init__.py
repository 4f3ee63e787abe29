"""agpipe.pipeline."""
