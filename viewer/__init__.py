"""Seeing gaitforge runs: the monitor-stream scene reader, a browser viewer and video rendering."""
