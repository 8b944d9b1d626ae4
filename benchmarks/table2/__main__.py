"""``python -m benchmarks.table2``: :func:`benchmarks.table2.table.main`."""

from benchmarks.table2.table import main

raise SystemExit(main())
