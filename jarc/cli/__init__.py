"""`jarc`: the command line, the application layer on top of jarc, its studies and `tuning`.

Each command is one module of this package (`simulate`, `reproduce`, `montecarlo`, `tune`)
with `register(subparsers, summary)` and its run functions; `main` imports only the module of the command it
runs (the registry below holds every command's one-line summary for `--help`). A command
parses its flags, checks them before any work (exit 2 with one line naming the flag, the
value and the unit), calls the library, prints a table and writes its files into `--out`.
Every command keeps JAX's persistent compilation cache (`--compilation-cache DIR|off`, or
`$JARC_COMPILATION_CACHE`; default `~/.cache/jarc/jax-compilation-cache`), so a second run
reads its compiled programs back instead of compiling them.

Exit status: 0 done; 1 the simulated rollout diverged (`jarc simulate`: the figure and
metrics.json are written, with `ok: false`, `failure_time_s` and null metrics); 2 bad input
(a flag, an input file, a used `--out` without `--resume` or `--overwrite`, an `--out` that
cannot be written or that another run holds: checked before anything runs) or a file that
could not be written during the run (a full disk: no temporary file is left, and `--resume`
continues from what was written); 130 interrupted (`jarc tune` has written a checkpoint: run
it again with `--resume`)."""

import argparse
import importlib
import sys

from ._common import (
    EXIT_BAD_INPUT,
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    RolloutDiverged,
    start_compilation_cache,
)


#: The commands: name -> (module, one-line summary, the library call behind it).
COMMANDS = {
    "simulate": ("jarc.cli.simulate", "run one closed-loop rollout", "jarc.simulate"),
    "reproduce": (
        "jarc.cli.reproduce",
        "reproduce a paper's figures and claims (quarter-car = seed1, cylinder = seed2)",
        "jarc.studies.<study>.reproduce",
    ),
    "montecarlo": (
        "jarc.cli.montecarlo",
        "batched Monte Carlo robustness run",
        "jarc.montecarlo",
    ),
    "tune": (
        "jarc.cli.tune",
        "robust gradient tuning of controller gains",
        "tuning.compare_designs, tuning.pareto_sweep",
    ),
}

_EPILOG = (
    "commands and the library call behind each: "
    + "; ".join(f"{name}: {call}" for name, (_, _, call) in COMMANDS.items())
    + ". Layers: jarc (plants, signals, control, engine, metrics, Monte Carlo) -> "
    "jarc.studies -> tuning -> jarc.cli. Exit status: 0 done; 1 the simulated rollout "
    "diverged (files written, metrics null); 2 bad input, an unwritable or used --out "
    "included (checked before anything runs), or a file that could not be written (a full "
    "disk); 130 interrupted (jarc tune: rerun with --resume)"
)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with `command`, that command's module registers its full sub-parser (the
    others are listed by their summaries only, and their modules are not imported)."""
    parser = argparse.ArgumentParser(
        prog="jarc", description=__doc__.split("\n\n")[0], epilog=_EPILOG
    )
    parser.add_argument(
        "--cpu-cores",
        type=int,
        default=None,
        metavar="N",
        help="run XLA's CPU runtime on N cores (default: all the process may use); on a "
        "2-core machine 1 is faster for gradients, see jarc.use_cpu_cores",
    )
    parser.add_argument(
        "--compilation-cache",
        default=None,
        metavar="DIR|off",
        help="JAX's persistent compilation cache: a second run of a command reads its compiled "
        "programs back instead of compiling them (default: $JARC_COMPILATION_CACHE, else "
        "~/.cache/jarc/jax-compilation-cache; off turns it off)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, summary, _) in COMMANDS.items():
        if name == command:
            importlib.import_module(module).register(sub, summary)
        else:
            sub.add_parser(name, help=summary, add_help=False)
    return parser


def _command_of(argv) -> str | None:
    """The first argument naming a command (the global flags `--cpu-cores` and
    `--compilation-cache` take a value)."""
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg in ("--cpu-cores", "--compilation-cache"):
            skip = True
        elif arg in COMMANDS:
            return arg
    return None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_command_of(argv)).parse_args(argv)
    try:
        start_compilation_cache(args.compilation_cache)
        if args.cpu_cores is not None:
            import jarc

            try:
                jarc.use_cpu_cores(args.cpu_cores)
            except RuntimeError as err:
                raise ValueError(f"--cpu-cores: {err}") from err
        args.run(args)
    except ValueError as err:
        print(f"jarc: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RolloutDiverged as err:
        print(f"jarc: error: {err}", file=sys.stderr)
        return EXIT_DIVERGED
    except OSError as err:  # a full disk, a file size limit, a directory gone mid-run
        where = f" {err.filename}" if err.filename else ""
        print(
            f"jarc: error: cannot write{where}: {err.strerror or err} (no partial file is "
            "left; free space and rerun with --resume where the command has it)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("jarc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


__all__ = ["COMMANDS", "build_parser", "main"]
