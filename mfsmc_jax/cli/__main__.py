"""``python -m mfsmc_jax.cli``: the ``mfsmc-jax`` command."""

from mfsmc_jax.cli import main

raise SystemExit(main())
