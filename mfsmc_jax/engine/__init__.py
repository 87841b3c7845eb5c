"""Many flights: ``parallel`` (a batch over all local devices), ``sweep`` (a sweep config -> one
table row per flight, in resumable chunks), ``margin`` (the critical value of a parameter by
batched bisection), ``flights`` (single flights with a trace) and ``results`` (Parquet chunks,
merged table and manifest on disk).
"""
