"""The simulated-clock soak and its register check."""
