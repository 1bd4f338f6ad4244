"""Recorder service: MCAP writing and reading (`mcap_io.py`) and its shell (`__main__.py`)."""
