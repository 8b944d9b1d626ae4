"""``python -m sim``: run the simulator node (same as ``emp-sim``)."""

from .sim_node import main

if __name__ == "__main__":
    main()
