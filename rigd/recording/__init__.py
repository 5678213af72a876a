"""The MCAP log: the file, the writer process the daemon hands it to, the
live Foxglove view. The interface they implement is :class:`rigd.core.sink.Sink`.
"""
