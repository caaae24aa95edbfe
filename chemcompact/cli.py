"""The chemcompact command line.

    chemcompact run CONFIG [--out DIR]          whole study (resumable: rerun to continue)
    chemcompact pack CONFIG [--out DIR]         only generate the pack
    chemcompact compact CONFIG [--out DIR]      pack, mechanical loading and chemical compaction
    chemcompact permeability SNAPSHOT [...]     network + Stokes permeability of one stage snapshot
    chemcompact plot DIR                        figures from a study folder
    chemcompact sweep CONFIG... [--scheduler ADDRESS]   many studies over Dask, one merged table
    chemcompact keys [--dim 2|3] [--markdown]   every config key: unit, default, allowed range, meaning

Errors in the input print one line (error: ...) and exit with status 2.
A study folder records what made it (provenance.json, resolved_config.toml);
Ctrl-C stops with exit status 130, and rerunning the same command resumes; ``--restart`` (run,
compact) discards an unfinished compaction's checkpoints and reruns it from the loaded state.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
from contextlib import ExitStack
from pathlib import Path

from chemcompact import __version__
from chemcompact_core.atomic import WRITE_ERRNOS
from chemcompact_core.errors import ChemcompactError, InputError, OutputError, require
from chemcompact.folder import Paths, check_out_dir, discard_compaction
from chemcompact.lock import folder_lock, study_folder_of
from chemcompact.progress import Progress

# The modules that run a command (chemcompact.config and .pipeline, which load dem; .sweep;
# porescale) are imported inside the command functions, so that ``chemcompact --help`` and a
# mistyped command answer at once.

__all__ = ["COMPILE_MESSAGE", "build_parser", "error_line", "main", "numba_cache_cold", "run"]

_BAR = None   # the progress bar on screen, cleared before any message and on interrupt


def _out_dir(args) -> Path:
    return check_out_dir(Path(args.out) if args.out else Path("outputs") / Path(args.config).stem)


def _progress(args, label: str):
    global _BAR
    _BAR = Progress(label, quiet=args.quiet)
    return _BAR


def _logger(args):
    if args.quiet:
        return lambda *a, **k: None

    def log(msg):
        if _BAR is not None:
            _BAR.clear()
        print(msg, file=sys.stderr, flush=True)

    return log


COMPILE_MESSAGE = "compiling Numba kernels (first run only, about 1-2 min)"


def numba_cache_cold() -> bool:
    """True when the on-disk Numba cache holds no compiled DEM driver kernel (``stepping.advance``),
    so the command's first kernel call compiles; looked up without importing ``dem``."""
    import importlib.util

    spec = importlib.util.find_spec("dem")
    if spec is None or not spec.submodule_search_locations:
        return False
    pattern = "stepping.advance-*.nbi"
    if any(next((Path(d) / "__pycache__").glob(pattern), None) for d in spec.submodule_search_locations):
        return False
    cache_dir = os.environ.get("NUMBA_CACHE_DIR")
    return not (cache_dir and next(Path(cache_dir).rglob(pattern), None))


def _note_compile(args) -> None:
    """Say on stderr (not with --quiet) that the first kernel call compiles, when the cache is cold."""
    if numba_cache_cold():
        _logger(args)(COMPILE_MESSAGE)


def _hold(args, folder: Path, hint: str = "wait for it or give another --out") -> None:
    """Lock ``folder`` (:func:`chemcompact.lock.folder_lock`) until the command ends."""
    args.locks.enter_context(folder_lock(folder, hint=hint, log=_logger(args)))


def _study_config(args):
    """The config of a run/pack/compact command, with the command-line overrides applied and reported."""
    from chemcompact.config import load_config, with_overrides

    cfg = load_config(args.config)
    over = {}
    if getattr(args, "no_stokes", False) and (getattr(args, "stokes_resolution", None) is not None
                                              or getattr(args, "stokes_stages", None) is not None):
        raise InputError("--no-stokes contradicts --stokes-resolution/--stokes-stages: give one or the other")
    if getattr(args, "no_stokes", False):
        over["stokes"] = False
    if getattr(args, "stokes_resolution", None) is not None:
        over["stokes"] = True
        over["stokes_resolution"] = _flag_number("--stokes-resolution", args.stokes_resolution, "stokes_resolution",
                                                 cfg["pack"]["dim"])
    if getattr(args, "stokes_stages", None) is not None:
        over["stokes"] = True
        over["stokes_stages"] = _stage_list(args.stokes_stages)
        n = cfg["stages"]["n_stages"]
        bad = [k for k in over["stokes_stages"] if k > n]
        if bad:
            raise InputError(f"--stokes-stages {args.stokes_stages}: stage {bad[0]} is not a stage of this study, "
                             f"which has stages 0..{n} ([stages] n_stages = {n}): give stages from 0 to {n}")
    if over:
        cfg, lines = with_overrides(cfg, {"permeability": over})
        for line in lines:
            _logger(args)(f"override: {line}")
    return cfg


def _flag_number(flag: str, value: float, key: str, dim: int = 2) -> float:
    """A number given on the command line for the ``[permeability]`` key ``key``, checked as the config
    checks it (finite, in the allowed range; a whole number for an integer key); errors name the flag
    and the key."""
    from chemcompact.schema import SCHEMA

    spec = SCHEMA["permeability"][key]
    value = value if spec.kind is int else float(value)
    spec.convert("permeability", key, value, dim, where=f"{flag} ([permeability] {key})")
    return value


def _stage_list(text: str) -> list[int]:
    try:
        out = [int(x) for x in text.replace(" ", "").split(",") if x]
    except ValueError:
        raise InputError(f"--stokes-stages {text!r} is not a list of stage numbers: give e.g. --stokes-stages 0,4") from None
    if not out or min(out) < 0:
        raise InputError(f"--stokes-stages {text!r} is not a list of stage numbers >= 0: give e.g. --stokes-stages 0,4")
    return out


def cmd_run(args) -> int:
    from chemcompact.pipeline import run_study

    cfg = _study_config(args)
    _note_compile(args)
    paths = run_study(cfg, _out_dir(args), log=_logger(args), progress=_progress(args, "compaction"),
                      restart=args.restart)
    print(paths.results)
    return 0


def cmd_pack(args) -> int:
    from chemcompact.pipeline import make_pack
    from chemcompact.provenance import claim_folder

    cfg = _study_config(args)
    _note_compile(args)
    paths = Paths(_out_dir(args))
    _hold(args, paths.root)
    claim_folder(cfg, paths)
    make_pack(cfg, paths, log=_logger(args))
    print(paths.pack)
    return 0


def cmd_compact(args) -> int:
    from chemcompact.pipeline import check_study, load_mechanically, make_pack, run_compaction
    from chemcompact.provenance import claim_folder

    cfg = _study_config(args)
    check_study(cfg, _logger(args))
    _note_compile(args)
    paths = Paths(_out_dir(args))
    _hold(args, paths.root)
    claim_folder(cfg, paths)
    log = _logger(args)
    pack = make_pack(cfg, paths, log)
    if args.restart:
        discard_compaction(paths, log)
    sim = None if paths.compaction_done.exists() else load_mechanically(cfg, pack, paths, log)
    run_compaction(cfg, sim, paths, log, _progress(args, "compaction"))
    print(paths.runlog)
    return 0


def cmd_permeability(args) -> int:
    from chemcompact.pipeline import stage_row
    from porescale.snapshot import read_snapshot
    from porescale.stage import StageSettings, write_stage_vtk

    study = study_folder_of(args.vtk) if args.vtk else None
    if study is not None:             # VTK files into a study folder: one writer there
        _hold(args, study, hint="wait for it or give another --vtk folder")
    snap = read_snapshot(args.snapshot)
    if not args.no_stokes:
        _flag_number("--resolution", args.resolution, "stokes_resolution", snap.dim)
    if args.hydraulic_factor is not None:
        snap.hydraulic_factor = _flag_number("--hydraulic-factor", args.hydraulic_factor, "hydraulic_factor", snap.dim)
    if not args.no_stokes:
        _flag_number("--window-grains", args.window_grains, "stokes_window_grains", snap.dim)
        _flag_number("--levels", args.levels, "stokes_levels", snap.dim)
        require(not (args.window_grains == 0 and snap.shape == "cylinder" and args.side_bc != "no-slip"),
                "--window-grains 0 solves the whole cylinder, with its mantle a wall: add --side-bc no-slip, "
                "or give --window-grains >= 1 for a window")
    settings = StageSettings(stokes=not args.no_stokes, stokes_resolution=args.resolution, converge=args.converge,
                             stokes_window_grains=args.window_grains, stokes_window_box=args.window_box,
                             stokes_levels=args.levels, side_bc=args.side_bc, stokes_grading=args.grading)
    sp = stage_row(snap, settings, not args.no_stokes, _logger(args), {})
    for m in sp.messages:
        _logger(args)(m)
    print(json.dumps(sp.row, indent=1), flush=True)    # the result first: a failing VTK write keeps it
    if args.vtk:
        try:
            write_stage_vtk(sp, args.vtk, snap.stage)
        except OSError as exc:
            if exc.errno not in WRITE_ERRNOS:
                raise
            raise InputError(f"cannot write {exc.filename}: {exc.strerror}: the row above is complete; "
                             "give a writable --vtk folder") from None
    return 0


def cmd_plot(args) -> int:
    from chemcompact.config import load_config
    from chemcompact.pipeline import make_plots

    paths = Paths(args.dir)
    cfg = load_config(args.config) if args.config else _config_of(paths)
    try:
        made = make_plots(cfg, paths, log=_logger(args))
    except OSError as exc:
        if exc.errno not in WRITE_ERRNOS:
            raise
        full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
        raise InputError(f"cannot write {exc.filename}: {exc.strerror}: the figures go into {paths.plots}: "
                         + ("free disk space" if full else "plot a writable copy of the study folder")) from None
    for p in made:
        print(p)
    return 0


def _config_of(paths):
    from chemcompact.config import load_config

    require(paths.root.is_dir(), f"{paths.root} is not a study folder: give the --out folder of a run")
    cfg_file = paths.resolved_config if paths.resolved_config.exists() else paths.config
    require(cfg_file.exists(), f"{paths.root} has no config.toml: give --config CONFIG")
    return load_config(cfg_file)


def cmd_sweep(args) -> int:
    from chemcompact.sweep import run_sweep

    table = run_sweep([Path(c) for c in args.configs], Path(args.out or "outputs/sweep"),
                      scheduler=args.scheduler, n_workers=args.workers, log=_logger(args))
    print(table)
    return 0


def cmd_keys(args) -> int:
    from chemcompact.schema import keys_markdown, keys_text

    print(keys_markdown() if args.markdown else keys_text(args.dim))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``chemcompact`` argument parser: one sub-command per study step, sweeps and the key listing."""
    parser = argparse.ArgumentParser(prog="chemcompact", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"chemcompact {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    common.add_argument("-v", "--verbose", action="store_true", help="more diagnostics")
    sub = parser.add_subparsers(dest="command")
    for name, fn, helptext in (("run", cmd_run, "run a whole study"), ("pack", cmd_pack, "generate the pack"),
                               ("compact", cmd_compact, "pack, load and compact chemically")):
        p = sub.add_parser(name, parents=[common], help=helptext, description=helptext)
        p.add_argument("config", help="study TOML file")
        p.add_argument("--out", help="output folder (default outputs/<config name>)")
        if name != "pack":
            p.add_argument("--restart", action="store_true",
                           help="discard an unfinished compaction's checkpoints (a damaged one, say) and rerun it "
                                "from the last step fully written (loaded.npz)")
        if name == "run":
            p.add_argument("--no-stokes", action="store_true", help="network permeability only ([permeability] stokes = false)")
            p.add_argument("--stokes-resolution", type=float, metavar="R",
                           help="Stokes elements per median grain radius ([permeability] stokes_resolution)")
            p.add_argument("--stokes-stages", metavar="LIST",
                           help="Stokes only at these stages, e.g. 0,4 ([permeability] stokes_stages)")
        p.set_defaults(func=fn)
    p = sub.add_parser("permeability", parents=[common], help="permeability of one stage snapshot")
    p.add_argument("snapshot")
    p.add_argument("--resolution", type=float, default=4.0, help="Stokes elements per median grain radius")
    p.add_argument("--converge", action="store_true", help="refine the Stokes mesh until k changes < 1 %%")
    p.add_argument("--window-grains", type=int, default=500,
                   help="Stokes window of a 3-D cylinder snapshot: grain centres in it (default 500); 0: the "
                        "whole sample (a cylinder along its axis, with --side-bc no-slip)")
    p.add_argument("--window-box", action="store_true", help="a box snapshot too gets that window (default: whole box)")
    p.add_argument("--levels", type=int, default=2, metavar="N",
                   help="Stokes levels of each k for its error estimate k_stokes_err_<axis>: the solve at "
                        "--resolution and N - 1 coarser ones (1: no estimate; default 2; [permeability] stokes_levels)")
    p.add_argument("--side-bc", choices=("free-slip", "no-slip"), default="free-slip",
                   help="side walls of the calibrated network and Stokes (default free-slip; [permeability] side_bc)")
    p.add_argument("--grading", choices=("uniform", "film", "throat"), default="uniform",
                   help="3-D Stokes mesh size rule (default uniform; [permeability] stokes_grading)")
    p.add_argument("--no-stokes", action="store_true", help="network only")
    p.add_argument("--hydraulic-factor", type=float, help="override the snapshot's flow radius factor")
    p.add_argument("--vtk", help="folder for flow/network VTK files")
    p.set_defaults(func=cmd_permeability)
    p = sub.add_parser("plot", parents=[common], help="figures of a study folder")
    p.add_argument("dir")
    p.add_argument("--config", help="study TOML (default DIR/resolved_config.toml, else DIR/config.toml)")
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser("sweep", parents=[common], help="many studies over Dask")
    p.add_argument("configs", nargs="+")
    p.add_argument("--out", help="sweep folder (default outputs/sweep)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster workers")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("keys", help="list every config key with unit, default, allowed range and meaning")
    p.add_argument("--dim", type=int, choices=(2, 3), help="defaults and ranges of a 2-D or 3-D study")
    p.add_argument("--markdown", action="store_true", help="as the README's Markdown table")
    p.set_defaults(func=cmd_keys)
    return parser


def _mpi_world_size() -> int:
    """The MPI world size this process was started in by ``mpiexec`` (from the environment
    Open MPI's and MPICH's launchers set), 1 if none; MPI itself is not started."""
    for key in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE"):
        if os.environ.get(key, "").isdigit():
            return int(os.environ[key])
    return 1


def error_line(exc: Exception) -> str | None:
    """The one line for an error the user can act on: a ChemcompactError's message; a file the system
    refuses to write (read-only, disk full, no permission) with its path and the ``--out`` fix;
    None for any other OSError (a bug: its traceback is kept)."""
    if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
        what = "write" if isinstance(exc, OutputError) or exc.errno not in (errno.EACCES, errno.EPERM) else "access"
        fix = "free disk space or give another --out" if exc.errno in (errno.ENOSPC, errno.EDQUOT) \
            else "give a writable --out"
        return f"cannot {what} {exc.filename or 'an output file'}: {exc.strerror or exc}: {fix}"
    return str(exc) if isinstance(exc, ChemcompactError) else None


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); the exit status: 0, 2 on an input
    error (one line on stderr), 130 on Ctrl-C."""
    global _BAR
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    _BAR = None
    try:
        n = _mpi_world_size()
        if n > 1:
            raise InputError(f"chemcompact was started on {n} MPI ranks, and every rank would run the whole study: "
                             "run it without mpiexec (stokes_solver = \"petsc\" works on one rank), and a stage's "
                             "Stokes solve on N ranks with `mpiexec -n N python -m porescale.petsc_stokes "
                             "STUDY/snapshots/stage_NNNN.npz`")
        with ExitStack() as held:     # the study folders a command locks (chemcompact.lock), until it ends
            args.locks = held
            return args.func(args)
    except (ChemcompactError, OSError) as exc:
        line = error_line(exc)
        if line is None:
            raise
        if _BAR is not None:
            _BAR.clear()
        print(f"error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if _BAR is not None:
            _BAR.clear()
        print("\ninterrupted: rerun the same command to resume", file=sys.stderr)
        return 130


def run() -> None:
    """The ``chemcompact`` command: exit with :func:`main`'s status. After Ctrl-C the status is 130
    for certain: the process ends at once (streams flushed, every lock and helper already released
    by ``main``), since an interpreter that saw a KeyboardInterrupt inside code it ran on a
    library's behalf ends itself by SIGINT at exit instead of with the status it was given."""
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


if __name__ == "__main__":
    run()
