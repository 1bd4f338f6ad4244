"""Recorder service: every agpf/** message to MCAP (issue 4; not built yet)."""
