"""Single flights with a trace: the one place that flies a flight and tabulates what it recorded.

Used by ``mfsmc-jax simulate`` (a scenario's flight, or several laws on the same noise) and by the
time-series figures of sweep results, which re-fly chosen flights of a sweep (sweeps store no
traces): each is rebuilt from the manifest (:func:`mfsmc_jax.engine.sweep.flight_setup`: its
parameters, axis values and noise key), so it is the flight of the table, tick for tick.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, cast

from mfsmc_jax.config import ConfigError

if TYPE_CHECKING:  # numpy, pandas and JAX are imported on use: the CLI imports this module
    import pandas as pd

    from mfsmc_jax.params import Params, SimConfig

DEFAULT_TRACE_EVERY = 4  # control ticks per trace row: 100 Hz at 400 Hz


class Flight(NamedTuple):
    """One flown flight: metrics as Python values and the trace as a table."""

    metrics: dict[str, float | bool]
    trace: pd.DataFrame


def fly(params: Params, config: SimConfig, key: Any, trace_every: int = DEFAULT_TRACE_EVERY) -> Flight:
    """Simulate one flight with the PRNG key ``key``, recording every ``trace_every``-th tick.

    Returns:
        Flight with the :class:`~mfsmc_jax.flight.metrics.FlightMetrics` fields (``diverged`` a bool,
        ``t_fail`` inf when the flight did not diverge) and a DataFrame with the columns of
        :func:`~mfsmc_jax.flight.closed_loop.trace_columns` (t [s], true states, estimates,
        references, inputs).
    """
    import jax
    import numpy as np
    import pandas as pd

    from mfsmc_jax.flight.closed_loop import simulate_jit, trace_columns

    if trace_every < 1 or trace_every > config.n_ticks:
        raise ConfigError(f"trace_every {trace_every}: allowed 1..{config.n_ticks} (the flight's ticks)")
    result = jax.block_until_ready(simulate_jit(params, key, config, trace_every))
    metrics = {
        name: bool(value) if name == "diverged" else float(value)
        for name, value in result.metrics._asdict().items()
    }
    columns = {name: np.asarray(v) for name, v in trace_columns(result.trace).items()}
    return Flight(metrics, pd.DataFrame(columns))


def run_flight(
    params: Params,
    config: SimConfig,
    seed: int = 0,
    trace_every: int = DEFAULT_TRACE_EVERY,
    flight: int = 0,
) -> Flight:
    """:func:`fly` with the noise key of flight ``flight`` of a sweep with master seed ``seed``,
    ``fold_in(fold_in(key(seed), NOISE), flight)`` (:func:`mfsmc_jax.streams.flight_key`; the key
    ``mfsmc-jax simulate --seed N --flight I`` uses): a sweep's flight re-flown on its scenario
    (its axis values written in) has the sweep's noise."""
    from mfsmc_jax import streams

    return fly(params, config, streams.flight_key(seed, flight), trace_every)


def parse_flight(item: Any) -> tuple[str, int]:
    """``"law:id"`` or a ``(law, id)`` pair -> ``(law, id)``; ConfigError for anything else."""
    if isinstance(item, str):
        law, sep, fid = item.partition(":")
        if not sep or not fid.strip().isdigit():
            raise ConfigError(f"flight {item!r}: allowed: LAW:ID, e.g. pid:3")
        return law.strip(), int(fid)
    law, fid = item
    return str(law), int(fid)


def trace_sweep_flights(
    results_dir: str | Path, flights: Sequence, trace_every: int = DEFAULT_TRACE_EVERY
) -> dict[str, pd.DataFrame]:
    """Re-fly flights of a sweep with a trace: label -> trace DataFrame.

    ``flights`` holds ``(controller, flight_id)`` pairs or ``"law:id"`` strings; ``trace_every``
    is the number of control ticks per trace row. The label is ``"law #id"``, with the flight's
    status and grid values from the results table when there is one.
    """
    from mfsmc_jax.engine import results, sweep

    results_dir = Path(results_dir)
    if not (results_dir / "manifest.json").exists():
        raise ConfigError(
            f"results_dir {str(results_dir)!r}: no manifest.json there; "
            "allowed: a folder written by run_sweep or mfsmc-jax sweep"
        )
    if not flights:
        raise ConfigError("flights = []: allowed: one or more (controller, flight id) pairs")
    sw = sweep.sweep_from_manifest(results.load_manifest(results_dir))
    try:
        table = results.load_results(results_dir)
    except FileNotFoundError:
        table = None
    traces = {}
    for item in flights:
        law, fid = parse_flight(item)
        params, config, key = sweep.flight_setup(sw, law, fid)
        flown = fly(params, config, key, trace_every)
        name = f"{law} #{fid}"
        if table is not None:
            row = cast("pd.DataFrame", table[(table["controller"] == law) & (table["flight"] == fid)])
            if len(row):
                axes = ", ".join(f"{a.path}={row[a.path].iloc[0]:.3g}" for a in sw.grid)
                name += f" ({row['status'].iloc[0]}{'; ' + axes if axes else ''})"
        traces[name] = flown.trace
    return traces


def flight_toml(results_dir: str | Path, law: str, flight_id: int) -> str:
    """A scenario file (TOML) of one flight of a sweep: the sweep's scenario with the flight's
    axis values written in (float32, as the batch flew them) and its noise key in a ``[noise]``
    table, so that ``mfsmc-jax simulate FILE`` re-flies that row of the results table."""
    import tomli_w

    from mfsmc_jax.config import scenario_dict
    from mfsmc_jax.engine import results, sweep
    from mfsmc_jax.streams import NOISE

    sw = sweep.sweep_from_manifest(results.load_manifest(results_dir))
    params, config, _ = sweep.flight_setup(sw, law, flight_id)
    if sw.noise_tag != NOISE:
        raise ConfigError(f"{results_dir}: its flights fly another noise stream than a sweep's")
    header = f"# flight {flight_id} of {law} in {results_dir}: mfsmc-jax simulate FILE re-flies it\n"
    noise = {"seed": int(sw.seed), "flight": int(flight_id)}
    return header + tomli_w.dumps({**scenario_dict(params, config), "noise": noise})
