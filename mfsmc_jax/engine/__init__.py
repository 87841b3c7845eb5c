"""Many flights, returned as data (no figures here: :mod:`mfsmc_jax.outputs` writes and draws).

* ``batches``: padding a batch to a kernel's size, a batch's metrics as table rows;
* ``parallel``: a batch over all local devices;
* ``sweep``: a sweep config -> one table row per flight, in resumable chunks;
* ``margin``: the critical value of a parameter by batched bisection;
* ``tune`` and ``falsify``: CMA-ES searches over a sweep config's flights;
* ``cluster``: the same chunks and batches as tasks on a ``dask.distributed`` cluster;
* ``flights``: single flights with a trace;
* ``results``: Parquet chunks, merged table and manifest on disk;
* ``timing``: the speed measured on this machine, for estimates.
"""
