"""The entry points: the command line (``cli``, ``gmti-bias``), the benchmarks (``bench``), the
kernels' warm-up compile (``warmup``) and parameter sweeps on Dask (``sweep``; a sweep's table
is read back by ``core.evaluation.sweep_table``). They use the library through the facade,
``core.api``; nothing in the library imports them."""
