"""The `jaxstrain` command line: `demo`, `strain`, `relax`, `similarity`, `track`.

Every subcommand has `--help`, `--json` (machine-readable result on stdout)
and `--overwrite`; outputs are written atomically and an existing output is
never replaced without `--overwrite`. Input and usage errors print one line,
`jaxstrain: error: ...`, on stderr and exit with status 2; anything unexpected
prints one line too (status 1) and `--debug` shows the traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import warnings

from ._common import PROG, one_line
from ._signals import _interrupted, _sigterm_raises, _Terminated
from ._track_command import add_track_parser

# Nothing heavy is imported before `main` runs the command in a worker thread: the main thread
# only waits for it, so Ctrl-C is seen at once at every stage (imports, reading, XLA compilation,
# a relaxation running as one XLA program) and ends the run with one line and status 130.


def _command(name: str):
    def run(args):
        from . import _commands

        return getattr(_commands, name)(args)

    return run


cmd_demo, cmd_relax, cmd_similarity, cmd_strain = (
    _command(n) for n in ("cmd_demo", "cmd_relax", "cmd_similarity", "cmd_strain")
)


def _choice(p, flag: str, choices: list[str], text: str) -> None:
    """An option with `choices`, the first of them the default."""
    p.add_argument(flag, choices=choices, default=choices[0], help=text)


def _flags(p, *flags) -> None:
    """`store_true` options `(flag, help)`, in order."""
    for flag, text in flags:
        p.add_argument(flag, action="store_true", help=text)


def _add_align_arguments(p) -> None:
    """`--align` and `--landmarks` on a subcommand's parser (read in `_align`)."""
    _choice(
        p, "--align", ["auto", "none"], "auto (default): align the parameterisations of two meshes "
        "with their own uv (tube: rotation, reflection, loop order; disk: boundary placement; the "
        "same faces: vertex i <-> vertex i); none: the identity on the parameter domain as computed"
    )
    p.add_argument(
        "--landmarks",
        metavar="FILE",
        help="text file of landmark pairs, one per line: 'i j' (reference vertex, deformed "
        "vertex, 0-based, in the files' numbering) or 'x y z x y z' (a reference point and a "
        "deformed point, snapped to each mesh); they fix the alignment and attract each other "
        "during relaxation",
    )


def _add_holes_argument(p, more: str = "") -> None:
    _choice(
        p, "--holes", ["auto", "keep", "cap"], "open meshes, as the library's MeshSurface(V, F, "
        "holes=...): 'keep' maps a tube to the strip and a disk to the square; 'cap' closes every "
        "boundary loop by a fan around its centre and maps the closed mesh to the sphere (any "
        "number of loops); 'auto' (default) caps meshes with more than two loops and tubes whose "
        "strip map has needle cells (the LV's two valve rings, side by side), and keeps the rest"
        + more,
    )


def _add_grid_argument(p, text: str) -> None:
    p.add_argument("--grid", nargs=2, type=int, default=None, metavar=("NS", "NT"), help=text)


def _add_mesh_pair(p, formats: str, output: str) -> None:
    """`REF`, `DEF` and `-o/--output`."""
    p.add_argument("reference", metavar="REF", help="reference mesh" + formats)
    p.add_argument("deformed", metavar="DEF", help="deformed mesh" + formats)
    p.add_argument("-o", "--output", required=True, metavar="OUT", help=output)


def _version() -> str:
    from .. import __version__

    return __version__


def _subparser(sub, common, name: str, func, text: str, description: str):
    """A subcommand with the common options, running `func`."""
    p = sub.add_parser(name, parents=[common], help=text, description=description)
    p.set_defaults(func=func)
    return p


def _common_parser() -> argparse.ArgumentParser:
    """The options every subcommand has (`--json`, `--overwrite`, `--progress`, ...)."""
    common = argparse.ArgumentParser(add_help=False)
    _flags(common, ("--json", "print a machine-readable JSON result"),
           ("--overwrite", "replace existing outputs (default: refuse)"))
    bar = common.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="show progress bars on stderr (default: when stderr is a terminal)")
    bar.add_argument("--no-progress", dest="progress", action="store_false",
                     help="no progress bars")
    _flags(common, ("--float64", "compute in float64 (jax_enable_x64); default float32"))
    strict = common.add_mutually_exclusive_group()
    strict.add_argument("--strict", dest="strict", action="store_true", default=True,
                        help="exit with status 3 when a relaxation did not converge, the outputs "
                             "written (the default)")
    strict.add_argument("--no-strict", dest="strict", action="store_false",
                        help="exit with status 0 when a relaxation did not converge (still warned)")
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback on errors")
    return common


def _add_demo_parser(sub, common) -> None:
    p = _subparser(sub, common, "demo", cmd_demo, "run the paper's examples and the real heart",
                   "Reproduce paper Figs. 1 (also relaxed on the sphere), 8, 9, 10, a Fig. 12 "
                   "analogue and the real LV endocardium (000 -> 008) on embedded data; writes PNG "
                   "figures and summary.json.")
    p.add_argument("--out", default="jaxstrain-demo", metavar="DIR",
                   help="output folder (default: ./jaxstrain-demo)")
    _flags(p, ("--quick", "smaller grids, six frames of the beat (a fast smoke run)"))
    parts = ["fig1", "fig1_sphere", "fig8", "fig9", "fig10", "fig12", "heart", "track"]
    p.add_argument("--parts", nargs="+", metavar="PART", choices=parts,
                   help=f"run only these parts ({' '.join(parts)})")


def _add_strain_parser(sub, common) -> None:
    p = _subparser(sub, common, "strain", cmd_strain, "strain between two meshes",
                   "Strain of the map REF -> DEF. Same connectivity: exact per-face strain (vertex "
                   "i <-> vertex i). Otherwise both meshes are parameterised (disk -> square, tube "
                   "-> periodic strip) and correspond through the parameter domain. Writes "
                   "per-face and area-weighted per-vertex fields E1, E2, energy, J (and per-face "
                   "stretches, principal directions) on the reference mesh.")
    _add_mesh_pair(p, " (.obj .ply .off .stl)", "output mesh (.ply or .vtk)")
    _choice(p, "--method", ["auto", "faces", "domain"], "faces: same connectivity, per face; "
            "domain: through the parameter domain; auto (default): faces when the connectivity "
            "matches")
    _choice(p, "--on", ["reference", "deformed"],
            "which vertex positions the output mesh carries (default: reference)")
    p.add_argument("--figure", metavar="PNG", help="also draw E1, E2 into this PNG")
    _add_holes_argument(p, " (with --method domain)")
    _add_align_arguments(p)


def _add_relax_parser(sub, common) -> None:
    p = _subparser(sub, common, "relax", cmd_relax,
                   "refine the correspondence by strain relaxation",
                   "Relax the correspondence REF -> DEF on an NS x NT grid so that strain varies "
                   "smoothly (paper Sec. 5; two closed meshes: on a cubed sphere, after aligning "
                   "their spherical maps). Writes the refined correspondence and strain "
                   "before/after (.npz arrays, including for every reference vertex its "
                   "corresponding point on DEF: vertex_xyz, vertex_face, vertex_bary, and the "
                   "strain of the reference mesh before and after, per face and per vertex; or "
                   "that mesh with those fields as .vtk/.vtu/.ply, --mesh grid for the deformed "
                   "grid) and a before/after figure.")
    _add_mesh_pair(p, "", "output (.npz, .ply or .vtk)")
    _add_grid_argument(p, "grid size (default: from the meshes, about a third as many points as "
                       "REF has vertices, 64 to 512, in the proportion of its lengths along s and "
                       "t; closed meshes: N N cells per cube face side, default from the meshes)")
    p.add_argument("--levels", type=int, default=None, metavar="N",
                   help="hierarchy levels (default: 2 after a searched alignment, else 1)")
    _choice(p, "--boundary", ["slide", "fixed"],
            "boundary rows slide along their boundary (default) or stay fixed")
    p.add_argument(
        "--pins",
        metavar="FILE",
        help="text file of pins, one per line: reference parameter points 's t' (square, strip) "
        "or points 'x y z' on the reference mesh (snapped to it; any domain, closed meshes too)",
    )
    _flags(p, ("--raw-mesh", "relax on the piecewise-flat meshes themselves (default: on smooth "
                             "bicubic surfaces through samples of each mesh, which the "
                             "relaxation's linearisation needs)"))
    _add_holes_argument(p, "; and a tube kept on the strip whose strip relaxation does not converge is "
                        "relaxed again capped (the library's relax does the same)")
    _choice(p, "--mesh", ["reference", "grid"], "what a .vtk/.vtu/.ply OUT holds: REF's mesh "
            "with the strain before and after, per face and vertex (default), or the relaxation's "
            "deformed grid")
    p.add_argument("--figure", metavar="PNG", help="figure path (default: OUT with .png)")
    _flags(p, ("--no-figure", "do not draw the figure"))
    _add_align_arguments(p)


def _add_similarity_parser(sub, common) -> None:
    p = _subparser(sub, common, "similarity", cmd_similarity, "strain-based shape distances",
                   "Area-weighted mean strain energy after relaxation between each pair of shapes "
                   "(dimensionless; about 0 for a reparameterised copy). All meshes must share the "
                   "topology: disks, tubes, or closed (genus 0); closed meshes are relaxed pair by "
                   "pair on a cubed sphere, each pair aligned over the sphere's rotations and a "
                   "reflection.")
    p.add_argument("shapes", nargs="+", metavar="MESH", help="two or more mesh files")
    _add_grid_argument(p, "grid size (default 16 11); closed meshes: N N, the cubed sphere's N "
                       "cells per face side (6 N^2 points; the two numbers must be equal), default "
                       "from the meshes (6 N^2 near a quarter of the smallest vertex count, N in "
                       "8..32), one N for all pairs")
    p.add_argument("--csv", metavar="FILE", help="also write the table (or matrix) as CSV")
    _flags(p, ("--matrix", "print the distance matrix, not pairs"),
           ("--symmetric", "average both directions (a symmetric matrix)"))
    _add_holes_argument(p)
    _add_align_arguments(p)


def build_parser() -> argparse.ArgumentParser:
    common = _common_parser()
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Mechanical strain between surfaces in 3D, strain-relaxed correspondence "
        "and strain-based shape similarity. Map direction: reference -> deformed; principal "
        "Green strains E1 >= E2, dimensionless.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in (_add_demo_parser, _add_strain_parser, _add_relax_parser, _add_similarity_parser):
        add(sub, common)
    add_track_parser(sub, common)
    return parser


@contextlib.contextmanager
def _one_line_warnings():
    """Print warnings as one `jaxstrain: warning: ...` line each (no source line, no path)."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{PROG}: warning: {one_line(message)}", file=sys.stderr)

    previous = warnings.showwarning
    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


def main(argv: list[str] | None = None, *, exit_on_interrupt: bool | None = None) -> int:
    """Run the command line; returns the exit status.

    0: done; 1: unexpected failure; 2: usage or input error; 3: a relaxation
    did not converge (unless `--no-strict`); 130: interrupted (Ctrl-C), no
    output written; 143: terminated (SIGTERM), no output written. The command
    runs in a worker thread while this thread waits, so a signal is seen at
    once. `exit_on_interrupt` (default: when `argv` is `None`, i.e. the
    console script) ends the process right away with status 130 or 143
    instead of returning, abandoning the worker.
    """
    parser = build_parser()
    if exit_on_interrupt is None:
        exit_on_interrupt = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    box: dict = {}

    def work():
        try:
            box["status"] = _execute(args)
        except BaseException as err:  # noqa: BLE001 - handed to the main thread
            box["error"] = err

    worker = threading.Thread(target=work, name="jaxstrain-command", daemon=True)
    try:
        with _sigterm_raises():
            worker.start()
            while worker.is_alive():
                worker.join(0.05)
    except KeyboardInterrupt:
        return _interrupted(exit_on_interrupt)
    except _Terminated:
        return _interrupted(exit_on_interrupt, status=143, what="terminated")
    if "error" in box:
        if isinstance(box["error"], KeyboardInterrupt):
            return _interrupted(exit_on_interrupt)
        raise box["error"]  # --debug
    return box["status"]


def _execute(args) -> int:
    """The command, with errors turned into one line and an exit status (the worker thread)."""
    debug = bool(getattr(args, "debug", False))
    try:
        if getattr(args, "float64", False):
            import jax

            jax.config.update("jax_enable_x64", True)
        os.environ.setdefault("MPLBACKEND", "Agg")
        from .._util import cache
        from .._util.atomic import OutputSet
        from .._util.compile import set_one_shot

        set_one_shot()  # each program of a command runs once: compile for compile speed
        cache._enable_default()
        with _one_line_warnings(), OutputSet(args.overwrite) as outputs:
            args.outputs = outputs
            return int(args.func(args))
    except KeyboardInterrupt:
        raise
    except (ValueError, OSError) as err:  # InputError, FileExistsError, unreadable files, ...
        if debug:
            raise
        print(f"{PROG}: error: {one_line(err)}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001 - one line, not a traceback
        if debug:
            raise
        print(
            f"{PROG}: error: unexpected {type(err).__name__}: {one_line(err)} "
            "(rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1
