"""agpipe.outputs."""
