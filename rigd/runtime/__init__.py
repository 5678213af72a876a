"""The daemon's I/O: the host clock, the port, the pacing and loops that
drive the core on absolute deadlines, real-time setup, diagnostics logging.
"""
