"""The ``mtm`` command (also ``python -m mtm_jax.tools``).

::

    mtm sweep CONFIG [--out DIR] [--resume]   generalization sweep (mtm_jax.tools.sweep)
    mtm schema                                JSON Schema of the sweep configuration
    mtm datasets                              the built-in demos
    mtm dilemma CONFIG [--out DIR]            experiments.dilemma
    mtm adapt CONFIG [--out DIR]              experiments.adaptation
    mtm template CONFIG [--out DIR]           experiments.template
    mtm execute CONFIG [--out DIR]            experiments.execution (needs the sim extra)
    mtm studio [--port P] [--robot R] [--config FILE]   the interactive web view (studio extra)
    mtm --version

A user's mistake (a missing file, an invalid config, an output folder of another
configuration, a folder that cannot be written) is one message on stderr and exit status 2,
without a traceback; an interrupted command exits with 130 and resumes when run again.

Experiments are a registry (:data:`EXPERIMENTS`): a subcommand ``mtm NAME CONFIG [--out
DIR]`` per entry, whose module has ``run(config_path, out_dir) -> Path`` (see
``experiments/__init__.py`` for how to add one).

The JAX persistent compilation cache is enabled for every command that computes, in
``$MTM_JAX_CACHE_DIR`` or else ``$XDG_CACHE_HOME/mtm_jax/jax`` (``~/.cache/mtm_jax/jax``),
so repeated runs do not recompile. Nothing heavy is imported before a command needs it
(``mtm --version`` does not import JAX).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130


class Experiment(NamedTuple):
    """One ``mtm NAME CONFIG [--out DIR]`` subcommand: ``module.run(config, out)``."""

    name: str
    module: str
    help: str


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("dilemma", "experiments.dilemma",
               "the paper's generalization/pattern dilemma comparison (Fig. 4)"),
    Experiment("adapt", "experiments.adaptation",
               "online adaptation: obstacles (Fig. 6a) and goal perturbations (Fig. 6b)"),
    Experiment("template", "experiments.template",
               "templates fitted by gradient descent through morph_batch, leave-one-out"),
    Experiment("execute", "experiments.execution",
               "Algorithm 4 on a simulated arm (MuJoCo, the sim extra; Figs. 7-8)"),
)


class _UserError(Exception):
    """A mistake to report in one line, without a traceback."""


def cache_dir() -> Path:
    """Where the CLI keeps JAX's persistent compilation cache."""
    env = os.environ.get("MTM_JAX_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "mtm_jax" / "jax"


def enable_compilation_cache() -> Path:
    """Turn on JAX's persistent compilation cache (CLI only: a library must not change
    global JAX settings for its users)."""
    import jax

    path = cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    # Cache every compiled kernel, not only those that took > 1 s to compile.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def _version() -> str:
    from mtm_jax import __version__

    return f"mtm-jax {__version__}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mtm",
        description="Motion Trajectory Morphing: exact, batched, in JAX.",
        epilog="Run 'mtm COMMAND --help' for a command's options. The compilation cache is "
               "in $MTM_JAX_CACHE_DIR (default ~/.cache/mtm_jax/jax).",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "sweep", help="run a generalization sweep from a YAML config",
        description="Morph every demo of the config's dataset to its new start/goal "
        "queries and write a results table, trajectories, figures and summary.json. A "
        "rerun with the same config and output folder continues from the finished chunks "
        "(verified by checksum; corrupted ones are recomputed).",
    )
    p.add_argument("config", metavar="CONFIG", help="YAML sweep configuration (see configs/)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: the config's output.dir)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted sweep in the output folder; refuse to start afresh")
    g = p.add_argument_group(
        "across machines",
        "Run the same command on every machine, with one output folder on a shared file "
        "system: jax.distributed.initialize() connects the processes (cluster environments "
        "such as SLURM or Open MPI are detected; else give the three options below), each "
        "process solves its share of the chunks and process 0 writes the outputs.")
    g.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="address of process 0")
    g.add_argument("--num-processes", type=int, metavar="N", help="number of processes")
    g.add_argument("--process-id", type=int, metavar="I", help="this process's index, 0..N-1")
    p.set_defaults(handler=_cmd_sweep)

    p = sub.add_parser("schema", help="print the JSON Schema of sweep configurations",
                       description="Print the JSON Schema (draft 2020-12) of the sweep "
                       "configuration, for editors that validate YAML (e.g. "
                       "'mtm schema > mtm-sweep.schema.json').")
    p.set_defaults(handler=_cmd_schema)

    p = sub.add_parser("datasets", help="list the built-in demos",
                       description="List the built-in demos: the LASA shapes and the synthetic sine.")
    p.set_defaults(handler=_cmd_datasets)

    for exp in EXPERIMENTS:
        p = sub.add_parser(exp.name, help=exp.help, description=f"{exp.help} ({exp.module}.run).")
        p.add_argument("config", metavar="CONFIG", help="YAML experiment configuration")
        p.add_argument("--out", metavar="DIR", help="output folder (default: from the config)")
        p.set_defaults(handler=_cmd_experiment, module=exp.module)

    p = sub.add_parser("studio", help="the interactive web view (viser; the studio extra)",
                       description="Serve the interactive view (mtm_jax.tools.studio) on this "
                       "machine: drag the start, goal and obstacles and watch the morph, the "
                       "DMP and the robot answer.")
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1: this machine only)")
    p.add_argument("--robot", default="katana", help="katana, ur5e or a URDF path")
    p.add_argument("--config", metavar="FILE", help="open a sweep or execute config's scene")
    p.set_defaults(handler=_cmd_studio)
    return parser


def _cmd_sweep(args) -> int:
    from mtm_jax.tools.sweep import run_sweep

    given = [args.coordinator, args.num_processes, args.process_id]
    if any(v is not None for v in given) and not args.distributed:
        raise _UserError("--coordinator, --num-processes and --process-id need --distributed")
    enable_compilation_cache()
    if args.distributed:
        import jax

        try:
            jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
        except (ValueError, RuntimeError) as exc:
            raise _UserError(f"jax.distributed.initialize() failed: {exc}") from None
    t0 = time.perf_counter()
    result = run_sweep(args.config, args.out, resume=args.resume)
    if result.summary is None:
        import jax

        print(f"process {jax.process_index()}: finished its chunks in "
              f"{time.perf_counter() - t0:.1f} s; process 0 writes the outputs")
        return 0
    s = result.summary
    n = sum(r["queries"] for r in s["runs"])
    state = "all converged" if s["all_converged"] else "NOT all converged (see the table)"
    mb = s.get("disk_bytes", {}).get("total", 0) / 1e6
    print(f"{s['sweep']}: {n} quer{'y' if n == 1 else 'ies'} in {len(s['runs'])} run(s), "
          f"{time.perf_counter() - t0:.1f} s, {state}")
    print(f"results in {result.out_dir}/ (table {result.table.name}, summary.json, "
          f"{len(s['figures'])} figures, {mb:.0f} MB)")
    return 0


def _cmd_schema(args) -> int:
    from mtm_jax.tools.config import json_schema

    print(json.dumps(json_schema(), indent=2))
    return 0


def _cmd_datasets(args) -> int:
    from mtm_jax.data import lasa_shapes

    shapes = lasa_shapes()
    print(f"lasa: {len(shapes)} shapes x 7 demos x 1000 samples, 2-D, mm "
          "(dataset: {source: lasa, shapes: [...]})")
    for name in shapes:
        print(f"  {name}")
    print("sine: the paper's Fig. 2 demo, 1-D (dataset: {source: sine, samples: T})")
    print("files: your own (T, D) demos in .npy, .npz or .csv (dataset: {source: files, files: [...]})")
    return 0


def _cmd_experiment(args) -> int:
    try:
        module = importlib.import_module(args.module)
    except ModuleNotFoundError as exc:
        missing = exc.name or str(exc)
        if args.module.startswith(missing) or missing == args.module:
            raise _UserError(
                f"{args.module} is not available in this installation "
                "(run from a checkout of the repository that contains experiments/)"
            ) from None
        raise _UserError(
            f"{args.module} needs the module {missing!r}, which is not "
            "installed (see the README's installation options)"
        ) from None
    if not callable(getattr(module, "run", None)):
        raise _UserError(f"{args.module} has no run(config_path, out_dir)")
    enable_compilation_cache()
    path = module.run(args.config, args.out)
    print(f"results in {path}")
    return 0


def _cmd_studio(args) -> int:
    try:
        import viser  # noqa: F401 - the studio extra

        from mtm_jax.tools.studio.app import serve
    except ImportError as exc:
        raise _UserError(f"the studio needs {exc.name or 'viser'!r}, which is not installed: "
                         "pip install -e \".[studio]\"") from None
    enable_compilation_cache()
    try:
        serve(host=args.host, port=args.port, robot=args.robot, config=args.config)
    except KeyboardInterrupt:
        print("mtm studio: stopped", file=sys.stderr)
    except ValueError as exc:
        raise _UserError(str(exc)) from None
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mtm`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USER_ERROR
    from mtm_jax.tools.config import ConfigError
    from mtm_jax.tools.progress import Interrupted
    from mtm_jax.tools.store import StoreError

    try:
        return args.handler(args)
    except (ConfigError, StoreError, _UserError) as exc:
        print(f"mtm {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except BrokenPipeError:  # e.g. `mtm datasets | head`
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the flush at exit
        return 0
    except OSError as exc:  # e.g. a demo file that vanished, a folder that cannot be read
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"mtm {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return EXIT_USER_ERROR
    except Interrupted as exc:
        print(f"mtm {args.command}: {exc.message}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print(f"mtm {args.command}: interrupted; finished chunks are kept: run the same "
              "command again to continue", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
