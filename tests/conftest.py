"""Shared test set-up: MAVLink 2 before pymavlink is imported, one torch thread, headless plots."""

import os

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")
