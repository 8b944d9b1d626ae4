"""Adaptation: joints and Laplacian editing, the elastic policy, the rigid baseline, the runtime."""
