"""Tasks: object-relative start/end constraints, task files, the multi-step sequencer, learning."""
