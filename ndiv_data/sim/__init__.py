"""Warp simulations, one file per physical system, each with its NumPy reference."""
