"""Shipped scene models (the built-in outdoor site)."""
