"""Solving: LED groups to segment points, filters, gap filling, the offline pipeline (a recorded
take to angles) and the live solver (a frame at a time)."""
