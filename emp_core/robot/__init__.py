"""The robot model: FR3 constants (joint names, limits, frames) and the pinocchio kinematics."""
