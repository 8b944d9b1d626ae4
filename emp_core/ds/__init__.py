"""Dynamical systems: mixtures and clustering, Lyapunov functions and LMIs, LPV-DS, quaternion DS,
the SE(3) policy, its certificate and the reproduction check."""
