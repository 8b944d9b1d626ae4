"""Geometry: rotations and quaternions, the sphere's log/exp maps, pose composition, frames, symmetry."""
