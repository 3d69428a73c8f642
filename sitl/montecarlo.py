"""Monte Carlo of Theorem 1 and Remark 4: cases in chunks, seeds per chunk, workers, Dask.

Cases are numbered ``0 .. total-1`` and cut into chunks of ``chunk_cases``; chunk ``c`` draws
its initial conditions from ``np.random.SeedSequence(seed, spawn_key=(c,))`` (the ``c``-th
child of ``SeedSequence(seed).spawn``), so a case's initial state, and every figure, is the
same whichever process, worker or Dask scheduler runs its chunk and in whatever order.
Attitudes are uniform on SO(3) (:func:`sitl.batch.uniform_quaternions`), rates uniform in
the box ``[-r_i, r_i]``.  With a roll/pitch grid (region of attraction, Remark 4) each cell
gets ``cases`` samples of yaw (uniform) and rates at its roll and pitch.

The chunks run in this process (``workers=1``), in a pool of processes, or on a Dask
distributed cluster (``scheduler``); the results are reduced here chunk by chunk
(:class:`sitl.montecarlo_report.Aggregate`), so memory stays bounded whatever ``total``.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from airframe.vehicle import Vehicle
from autopilot import quaternion as quat
from autopilot.law import Gains
from mavlink_dialect.cliargs import UsageError
from sitl.batch import LoopSpec, uniform_quaternions
from sitl.montecarlo_options import BACKENDS, CHUNK_CASES, LAWS, MODELS

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]



class MonteCarloError(UsageError):
    """A run that cannot start or finish (bad configuration, unreachable scheduler)."""


@dataclass(frozen=True, slots=True)
class MonteCarloConfig:
    """One Monte Carlo run (picklable: it is sent to every worker).

    ``cases`` is the number of cases, or of samples per cell with ``grid_step_deg``.
    """

    model: str
    law: str
    cases: int
    duration_s: float
    seed: int
    rates_box_rad_s: Vec3
    gains: Gains
    vehicle: Vehicle
    backend: str = BACKENDS[0]
    chunk_cases: int = CHUNK_CASES
    grid_step_deg: float | None = None

    def __post_init__(self) -> None:
        """Refuse what cannot run, naming the value."""
        if self.model not in MODELS:
            raise MonteCarloError(f"unknown model {self.model!r}; choose {', '.join(MODELS)}")
        if self.law not in LAWS:
            raise MonteCarloError(f"unknown law {self.law!r}; choose {', '.join(LAWS)}")
        if self.backend not in BACKENDS:
            raise MonteCarloError(f"backend {self.backend!r} is not available here; "
                                  f"choose {', '.join(BACKENDS)}")
        if self.cases < 1 or self.chunk_cases < 1:
            raise MonteCarloError("cases and chunk size must be at least 1")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise MonteCarloError(f"duration must be a positive number, got {self.duration_s}")
        if len(self.rates_box_rad_s) != 3 or not all(
                math.isfinite(r) and r >= 0.0 for r in self.rates_box_rad_s):
            raise MonteCarloError("the rate box needs 3 finite values >= 0")
        step = self.grid_step_deg
        if step is not None and not (math.isfinite(step) and 0.0 < step <= 90.0):
            raise MonteCarloError(f"the grid step must be in (0, 90] deg, got {step}")

    @property
    def quadrotor(self) -> bool:
        """True for the quadrotor model (32)-(42), False for the rigid body (5)-(6)."""
        return self.model == "quadrotor"

    @property
    def spec(self) -> LoopSpec:
        """The closed loop the kernels fly."""
        return LoopSpec.of(self.law, self.gains, self.vehicle, self.duration_s)

    def grid_axes_deg(self) -> tuple[Array, Array]:
        """Roll (-180..180) and pitch (-90..90) values of the grid (deg), STEP apart."""
        step = self.grid_step_deg
        if step is None:
            return np.zeros(0), np.zeros(0)
        roll = np.arange(-180.0, 180.0 + 1e-9, step)
        pitch = np.arange(-90.0, 90.0 + 1e-9, step)
        return roll, pitch

    @property
    def cells(self) -> int:
        """Grid cells (1 without a grid)."""
        roll, pitch = self.grid_axes_deg()
        return roll.size * pitch.size if self.grid_step_deg is not None else 1

    @property
    def total_cases(self) -> int:
        """Cases over the whole run."""
        return self.cases * self.cells

    @property
    def chunks(self) -> int:
        """Number of chunks."""
        return -(-self.total_cases // self.chunk_cases)


class ChunkResult(NamedTuple):
    """One chunk: its first case index, initial states and per-case figures."""

    index: int
    start: int
    q0: Array
    omega0_rad_s: Array
    metrics: Array


def chunk_initial_states(config: MonteCarloConfig, index: int) -> tuple[int, Array, Array]:
    """First case index, attitudes ``(n, 4)`` and rates ``(n, 3)`` of chunk ``index``."""
    start = index * config.chunk_cases
    stop = min(config.total_cases, start + config.chunk_cases)
    if not 0 <= start < stop:
        raise MonteCarloError(f"chunk {index} is outside the run ({config.chunks} chunks)")
    n = stop - start
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(index,)))
    if config.grid_step_deg is None:
        q0 = uniform_quaternions(n, rng)
    else:
        roll, pitch = config.grid_axes_deg()
        cell = np.arange(start, stop) // config.cases
        yaw = rng.uniform(-math.pi, math.pi, n)
        q0 = quat.from_euler_zyx(np.radians(roll[cell % roll.size]),
                                 np.radians(pitch[cell // roll.size]), yaw)
    box = np.asarray(config.rates_box_rad_s, dtype=float)
    w0 = rng.uniform(-1.0, 1.0, (n, 3)) * box
    return start, q0, w0


def run_chunk(config: MonteCarloConfig, index: int) -> ChunkResult:
    """Fly chunk ``index`` (what a worker or a Dask task runs)."""
    from sitl.kernels import run_metrics

    start, q0, w0 = chunk_initial_states(config, index)
    metrics = run_metrics(config.spec, config.quadrotor, q0, w0, config.backend)
    return ChunkResult(index, start, q0, w0, metrics)


def _pooled(config: MonteCarloConfig, submit: Callable[[int], Any],
            wait: Callable[[set[Any]], tuple[set[Any], set[Any]]], window: int,
            result: Callable[[Any], ChunkResult]) -> Iterator[ChunkResult]:
    """Results as they complete, with at most ``window`` chunks in flight."""
    pending: set[Any] = set()
    nxt = 0
    while nxt < config.chunks or pending:
        while nxt < config.chunks and len(pending) < window:
            pending.add(submit(nxt))
            nxt += 1
        done, pending = wait(pending)
        for fut in done:
            yield result(fut)


def chunk_results(config: MonteCarloConfig, workers: int = 1,
                  scheduler: str | None = None) -> Iterator[ChunkResult]:
    """Every chunk's result, in completion order (which does not change any figure)."""
    if scheduler is not None:
        yield from _dask_results(config, scheduler)
    elif workers <= 1 or config.chunks == 1:
        for i in range(config.chunks):
            yield run_chunk(config, i)
    else:
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=min(workers, config.chunks),
                                    mp_context=ctx) as pool:
            try:
                yield from _pooled(
                    config, lambda i: pool.submit(run_chunk, config, i),
                    lambda p: cf.wait(p, return_when=cf.FIRST_COMPLETED), 2 * workers,
                    lambda f: f.result())
            finally:
                pool.shutdown(wait=True, cancel_futures=True)


def _dask_results(config: MonteCarloConfig, address: str) -> Iterator[ChunkResult]:
    """Chunks run as tasks of an existing Dask distributed cluster at ``address``."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise MonteCarloError("--scheduler needs Dask: pip install "
                              "'bounded-attitude-stack[dask]'") from None
    try:
        client = Client(address, timeout=5, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise MonteCarloError(f"cannot reach the Dask scheduler {address}: {exc}") from None
    try:
        window = 4 * max(1, len(client.scheduler_info().get("workers", {})))
        shared = client.scatter(config, broadcast=True)
        first = min(window, config.chunks)
        done = as_completed([client.submit(run_chunk, shared, i, pure=False)
                             for i in range(first)], loop=client.loop)
        nxt = first
        for fut in done:
            yield fut.result()
            fut.release()
            if nxt < config.chunks:
                done.add(client.submit(run_chunk, shared, nxt, pure=False))
                nxt += 1
    finally:
        client.close()
