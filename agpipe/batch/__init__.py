"""agpipe.batch."""
