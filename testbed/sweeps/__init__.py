"""Sweeps: a base spec and a grid of dotted-field values (``spec``), run serially, on a
process pool or on Ray (``run``), one row per run in an SQLite database (``db``), and the
report and Pareto front read back from it (``report``; ``records`` the points it draws)."""
