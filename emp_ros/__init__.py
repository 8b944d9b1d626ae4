"""emp_ros."""
