"""proxima actor in Python."""
