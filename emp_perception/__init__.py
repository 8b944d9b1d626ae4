"""emp_perception."""
