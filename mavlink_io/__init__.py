"""mavlink_io."""
