"""Simulated devices, scenes and their ground truth. Reached through ``sim://<scenario>`` URLs."""
