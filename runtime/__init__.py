"""The runtime around the pure code: the bus (Zenoh or in memory), security, MCAP I/O, Foxglove conversion and the service shell."""
