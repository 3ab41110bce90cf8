"""Recordings: one MCAP file of what a site's devices gave (record, replay, simulated scenes)."""
