"""Control laws, selected by name. Each module holds one law (see :mod:`.common`)."""

from __future__ import annotations

from mfsmc_jax.controllers import hosm, mfsmc, pid, smc
from mfsmc_jax.controllers.common import ControlLaw

LAWS: dict[str, ControlLaw] = {
    law.name: law for law in (pid.LAW, mfsmc.INPUT_LAW, mfsmc.STATE_LAW, hosm.LAW, smc.LAW)
}


def get(name: str) -> ControlLaw:
    """The control law called ``name``; a KeyError lists the laws that exist."""
    if name not in LAWS:
        raise KeyError(f"unknown controller {name!r} (allowed: {', '.join(LAWS)})")
    return LAWS[name]


__all__ = ["ControlLaw", "LAWS", "get"]
