"""The compiled (numba) steps of the estimation loop, each tested against its NumPy reference in
``core.filters`` / ``core.models`` (core/NOTATION.md lists them)."""
