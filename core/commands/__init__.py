"""The entry points: the command line (``cli``, ``gmti-bias``), the benchmarks (``bench``), the
kernels' warm-up compile (``warmup``), parameter sweeps on Dask (``sweep``) and a sweep's table
read back (``sweep_table``). They use the library through the facade, ``core.api``; nothing in
the library imports them except the facade's reader of sweep tables (``sweep_table``)."""
