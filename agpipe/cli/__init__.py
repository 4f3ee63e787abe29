"""agpipe.cli."""
