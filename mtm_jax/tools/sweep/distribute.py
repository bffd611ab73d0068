"""Distribution of a sweep's work: chunks, sharding over local devices, several processes.

- A run's queries are solved in chunks of ``chunk_size`` (:class:`Plan`); the last chunk is
  padded (with copies of its last query) so that every call has the same shape and the run
  compiles once.
- :class:`ChunkSolver` shards each chunk over the local JAX devices along the query axis (a
  1-D :class:`jax.sharding.Mesh`), padded to a multiple of the device count.
- Across machines (``jax.distributed.initialize()``, ``mtm sweep --distributed``), process
  ``rank`` of ``world`` solves the chunks ``k`` with ``k % world == rank`` into one output
  folder on a shared file system (:func:`owns`); process 0 waits for the others' chunks
  and writes the outputs.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Plan(NamedTuple):
    """How a run's ``n_queries`` queries are cut into chunks.

    Attributes:
        size: real queries per chunk (the last chunk may have fewer).
        padded: queries per ``morph_batch`` call: ``size`` rounded up to the device count.
        n_chunks: number of chunks.
        n_queries: number of queries of the run.
    """

    size: int
    padded: int
    n_chunks: int
    n_queries: int

    def bounds(self, k: int) -> tuple[int, int]:
        """Queries ``a:b`` of chunk ``k``."""
        return k * self.size, min((k + 1) * self.size, self.n_queries)


def plan(chunk_size: int, n_queries: int, n_devices: int) -> Plan:
    size = min(chunk_size, n_queries)
    padded = -(-size // n_devices) * n_devices
    return Plan(size, padded, -(-n_queries // size), n_queries)


def process() -> tuple[int, int]:
    """``(rank, world)``: this process's index and the number of JAX processes."""
    import jax

    return jax.process_index(), jax.process_count()


def owns(k: int, rank: int, world: int) -> bool:
    """Whether process ``rank`` of ``world`` solves chunk ``k``."""
    return k % world == rank


class ChunkSolver:
    """Calls :func:`mtm_jax.morph_batch` on one chunk, sharded over all local devices.

    With one device this is ``morph_batch`` itself. With several (GPUs, or CPU devices from
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N``), the chunk is split into equal
    contiguous parts along the query axis; each part is solved by ``morph_batch`` on its own
    device (the calls are asynchronous, so the devices work at the same time) and the parts
    are joined, without copies, into global arrays with a
    :class:`jax.sharding.NamedSharding` over a 1-D mesh of the devices (axis ``"query"``).
    The queries are independent problems, so the results are those of one device.

    Args:
        solver: a solver name or instance, as for ``morph_batch``.
        devices: the devices to use (default: ``jax.local_devices()``).
    """

    def __init__(self, solver, devices=None):
        import jax
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        from mtm_jax.solvers import resolve_solver

        self.solver = resolve_solver(solver)
        self.devices = list(jax.local_devices() if devices is None else devices)
        self.mesh = Mesh(np.asarray(self.devices), ("query",))
        self.sharding = NamedSharding(self.mesh, PartitionSpec("query"))

    @property
    def n_devices(self) -> int:
        return len(self.devices)

    def __call__(self, demos, starts, goals, lower=None, upper=None):
        """``morph_batch(demos (B, T, D), starts (B, D), goals (B, D), lower, upper)`` with
        ``B`` a multiple of :attr:`n_devices` and bounds ``None``, ``(D,)``, ``(T, D)`` or
        ``(B, T, D)``. Returns the (asynchronous) MorphResult, sharded along ``B``."""
        import jax

        import mtm_jax

        if self.n_devices == 1 or not self.solver.jittable:  # a host solver uses no device
            return mtm_jax.morph_batch(demos, starts, goals, lower, upper, solver=self.solver)
        b = len(starts)
        if b % self.n_devices:
            raise ValueError(f"starts: B = {b} is not a multiple of {self.n_devices} devices")
        per = b // self.n_devices

        def part(a, sl):
            return a[sl] if a is not None and np.ndim(a) == 3 else a

        parts = []
        for i, device in enumerate(self.devices):
            sl = slice(i * per, (i + 1) * per)
            args = (demos[sl], starts[sl], goals[sl], part(lower, sl), part(upper, sl))
            with jax.default_device(device), jax.enable_x64(True):
                # JAX inputs on the device: the outputs stay there (no host round trip)
                args = tuple(None if a is None else jax.device_put(a, device) for a in args)
                parts.append(mtm_jax.morph_batch(*args, solver=self.solver))
        with jax.enable_x64(True):
            fields = [
                jax.make_array_from_single_device_arrays(
                    (b,) + shards[0].shape[1:], self.sharding, list(shards))
                for shards in zip(*parts)
            ]
        return type(parts[0])(*fields)


__all__ = ["ChunkSolver", "Plan", "owns", "plan", "process"]
