"""rigd: real-time control daemon for a propeller-beam test stand."""

__version__ = "0.1.0"
