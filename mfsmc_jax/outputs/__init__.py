"""Result files on disk: what each command writes, figures included (drawn by :mod:`mfsmc_jax.plotting`).

The engines return result objects and write no figure; these modules turn them into files:

* :mod:`.simulate`: one flight or several laws on the same noise (``metrics.json``,
  ``trace.parquet``, ``flight.png``);
* :mod:`.margin`, :mod:`.tune`, :mod:`.falsify`: the folders of those commands;
* :mod:`.page`: one HTML page per sweep results folder (JAX-free, draws nothing).
"""
