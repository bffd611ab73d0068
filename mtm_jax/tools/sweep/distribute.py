"""Distribution of a sweep's work: chunks, sharding over local devices, several processes.

- A run's queries are solved in chunks of ``chunk_size`` (:class:`Plan`); the last chunk is
  padded (with copies of its last query) so that every call has the same shape and the run
  compiles once.
- :class:`ChunkSolver` shards each chunk over the local JAX devices along the query axis (a
  1-D :class:`jax.sharding.Mesh`), padded to a multiple of the device count.
- Across machines (``mtm sweep --distributed``), process ``rank`` of ``world`` solves the
  chunks ``k`` with ``k % world == rank`` into one output folder on a shared file system
  (:func:`owns`); process 0 waits for the others' chunks and writes the outputs. The chunks
  are independent, so the processes need no collective and no network: they meet in the
  folder (:class:`Processes`). Each keeps a status file in ``.processes/`` (its state, its
  configuration's hash, a heartbeat), and checks the others' between chunks: a process
  that stopped (its pid is gone, or no heartbeat for ``peer_timeout``), failed (its error
  is in its file), runs another configuration, or never started ends the others with one
  :class:`PeerError` naming it. Finished chunks are kept: a rerun with any number of
  processes completes the sweep. (JAX's own distributed runtime aborts every process,
  from C++, when one dies: it is not used.)
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mtm_jax.tools.store import PROCESSES, StoreError, json_bytes, write_bytes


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


class PeerError(StoreError):
    """Another process of a multi-process sweep stopped, failed, runs another
    configuration or never started. The message names it (``why``) and says that the
    finished chunks are kept."""

    def __init__(self, why: str):
        super().__init__(f"{why}; {_KEPT}")
        self.why = why


_KEPT = ("the finished chunks are kept: run the same command again (on every process, or "
         "once without --distributed) to complete the sweep")


class Processes:
    """This process's place among the processes of one sweep, and their status files.

    Args:
        rank: this process's index, ``0 .. world - 1``.
        world: the number of processes.
        peer_timeout: seconds without a heartbeat (from another machine) before a process
            counts as stopped, and since this process started before a process that left
            no status counts as never started.
        beat_s: seconds between this process's heartbeats.
    """

    def __init__(self, rank: int, world: int, peer_timeout: float = 120.0, beat_s: float = 1.0):
        if not (isinstance(world, int) and world >= 1 and isinstance(rank, int)
                and 0 <= rank < world):
            raise StoreError(f"--process-id {rank} / --num-processes {world}: expected "
                             "0 <= process id < number of processes")
        self.rank, self.world = rank, world
        self.peer_timeout, self.beat_s = float(peer_timeout), float(beat_s)
        self.started = time.time()
        self.host, self.pid = socket.gethostname(), os.getpid()
        self.root: Path | None = None
        self.config_hash = ""
        self._state = {"state": "running", "error": None}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def detect(cls, num_processes: int | None, process_id: int | None,
               peer_timeout: float = 120.0) -> "Processes":
        """From ``--num-processes`` and ``--process-id``, else from SLURM
        (``SLURM_NTASKS``, ``SLURM_PROCID``), Open MPI (``OMPI_COMM_WORLD_SIZE``,
        ``OMPI_COMM_WORLD_RANK``) or PMI (``PMI_SIZE``, ``PMI_RANK``)."""
        if num_processes is None and process_id is None:
            for size, rank in (("SLURM_NTASKS", "SLURM_PROCID"),
                               ("OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"),
                               ("PMI_SIZE", "PMI_RANK")):
                if size in os.environ and rank in os.environ:
                    try:
                        return cls(int(os.environ[rank]), int(os.environ[size]), peer_timeout)
                    except ValueError:
                        pass
        if num_processes is None or process_id is None:
            raise StoreError("--distributed: give --num-processes and --process-id (or run "
                             "under SLURM or Open MPI, which set them)")
        return cls(process_id, num_processes, peer_timeout)

    # ------------------------------------------------------------------ this process

    def _file(self, rank: int) -> Path:
        assert self.root is not None
        return self.root / PROCESSES / f"{rank}.json"

    def _write(self) -> None:
        record = {"rank": self.rank, "world": self.world, "pid": self.pid, "host": self.host,
                  "started": self.started, "beat": time.time(),
                  "config_hash": self.config_hash, **self._state}
        try:
            write_bytes(self._file(self.rank), json_bytes(record))
        except StoreError:
            pass  # a folder that cannot be written fails the run itself, with its message

    def join(self, root, config_hash: str) -> None:
        """Announce this process in ``root`` and keep its heartbeat until :meth:`leave`."""
        self.root, self.config_hash = Path(root), config_hash
        self._write()

        def beat():
            while not self._stop.wait(self.beat_s):
                self._write()

        self._thread = threading.Thread(target=beat, name="mtm-heartbeat", daemon=True)
        self._thread.start()

    def leave(self, error: BaseException | None = None) -> None:
        """Stop the heartbeat; record ``done``, or ``failed`` with the error's message."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.root is None:
            return
        if error is None:
            self._state = {"state": "done", "error": None}
        else:
            text = getattr(error, "why", None) or " ".join(str(error).split()) or \
                type(error).__name__
            self._state = {"state": "failed", "error": text}
        self._write()

    def clear(self) -> None:
        """Delete every status file (process 0, once the sweep is complete)."""
        import shutil

        if self.root is not None:
            shutil.rmtree(self.root / PROCESSES, ignore_errors=True)

    # ------------------------------------------------------------------ the others

    def status(self, rank: int) -> dict | None:
        """The status file of process ``rank`` (None if missing or unreadable)."""
        try:
            rec = json.loads(self._file(rank).read_text())
            return rec if isinstance(rec, dict) else None
        except (OSError, ValueError, UnicodeDecodeError):
            return None

    def problem(self, rank: int) -> str | None:
        """What is wrong with process ``rank``, or None (running, done, or not started
        yet within ``peer_timeout``)."""
        rec = self.status(rank)
        now = time.time()
        if rec is None or float(rec.get("beat", 0)) < self.started - 5.0:  # none, or older
            if now - self.started > self.peer_timeout:
                return (f"process {rank} never started (no status in {self.root / PROCESSES} "
                        f"after {self.peer_timeout:.0f} s)")
            return None
        if rec.get("config_hash") != self.config_hash or rec.get("world") != self.world:
            return (f"process {rank} runs another configuration (hash "
                    f"{str(rec.get('config_hash'))[:12]} with {rec.get('world')} processes; "
                    f"this one {self.config_hash[:12]} with {self.world}): give every process "
                    "the same configuration file and --num-processes")
        if rec.get("state") == "failed":
            return f"process {rank} failed: {rec.get('error')}"
        if rec.get("state") == "done":
            return None
        if rec.get("host") == self.host and not _alive(int(rec.get("pid", -1))):
            if float(rec.get("beat", 0)) < self.started - 2.0 * self.beat_s:
                # It was gone two beats before this process started: an earlier run's
                # process (this run's has not started yet), not a peer that just died.
                if now - self.started > self.peer_timeout:
                    return (f"process {rank} never started (only the status of an earlier "
                            f"run's process in {self.root / PROCESSES} after "
                            f"{self.peer_timeout:.0f} s)")
                return None
            return f"process {rank} stopped (its pid {rec.get('pid')} on {self.host} is gone)"
        if now - float(rec.get("beat", 0)) > self.peer_timeout:
            return (f"process {rank} stopped (no heartbeat from {rec.get('host')} for "
                    f"{now - float(rec['beat']):.0f} s)")
        return None

    def seen(self, rank: int) -> bool:
        """Whether process ``rank`` has shown itself since this process started."""
        rec = self.status(rank)
        return rec is not None and float(rec.get("beat", 0)) >= self.started - 5.0

    def wait_for(self, rank: int, poll_s: float = 0.2) -> None:
        """Wait until process ``rank`` has shown itself (:meth:`check` ends the wait)."""
        while not self.seen(rank):
            self.check([rank])
            time.sleep(poll_s)

    def check(self, ranks=None) -> None:
        """Raise :class:`PeerError` for the first of ``ranks`` (default: every other
        process for process 0, process 0 for the others) that stopped, failed, runs
        another configuration or never started."""
        if self.world == 1 or self.root is None:
            return
        ranks = (range(1, self.world) if self.rank == 0 else (0,)) if ranks is None else ranks
        for r in ranks:
            if r != self.rank and (why := self.problem(r)) is not None:
                rec = self.status(r)
                if rec is not None and rec.get("state") not in ("done", "failed") and \
                        rec.get("host") == self.host and not _alive(int(rec.get("pid", -1))):
                    # Its process is gone: a run started again at once must not take the
                    # file for a process of its own run that died.
                    self._file(r).unlink(missing_ok=True)
                raise PeerError(why)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` of this machine runs (a zombie, killed but not yet reaped
    by its parent, does not)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # Linux: the state is the field after the parenthesized command name
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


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


__all__ = ["ChunkSolver", "PeerError", "Plan", "Processes", "owns", "plan"]
