"""Recorder service: its shell (`__main__.py`); MCAP writing and reading live in runtime/mcap_io.py."""
