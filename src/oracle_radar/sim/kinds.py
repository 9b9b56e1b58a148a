"""The names of the walks (Sec. V-B), apart from their generators: the command line lists
them without importing NumPy."""

TRAJECTORY_KINDS = ("in-line", "parallel", "circular", "free", "paral-diag", "vs-in-line")
