"""Run the jaxstrain benchmark suite: `python -m benchmarks [--quick] [--only NAME] [--out DIR]`."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
import traceback
from pathlib import Path

if __package__ in (None, ""):  # `python benchmarks/run.py`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

os.environ.setdefault("MPLBACKEND", "Agg")

BENCHMARKS = {
    "mesh_strain": "benchmarks.bench_mesh",
    "grid_strain": "benchmarks.bench_grid",
    "relax": "benchmarks.bench_relax",
    "locate": "benchmarks.bench_locate",
    "parameterisation": "benchmarks.bench_param",
    "similarity": "benchmarks.bench_similarity",
    "align": "benchmarks.bench_align",
    "cli": "benchmarks.bench_cli",
    "sphere": "benchmarks.bench_sphere",
    "cycle": "benchmarks.bench_cycle",
    "sequence": "benchmarks.bench_sequence",
    "objective": "benchmarks.bench_objective",
}
DEFAULT_OUT = Path(__file__).resolve().parent / "results"


def run_suite(names, mode: str, repeats: int, out: Path | None, echo=print) -> dict:
    """Run the named benchmarks; write `results.json` and `scaling.png` under `out` (if given)."""
    from benchmarks._timing import machine_info
    from benchmarks.report import plot, table, write_json

    machine = machine_info()
    rows, notes = [], {"mode": mode}
    for name in names:
        mod = importlib.import_module(BENCHMARKS[name])
        reason = mod.unavailable() if hasattr(mod, "unavailable") else None
        if reason:
            notes[name] = f"skipped: {reason}"
            echo(f"[{name}] skipped: {reason}")
            continue
        t0 = time.perf_counter()
        echo(f"[{name}] running ({mode}) ...")
        try:
            new = mod.run(mode, repeats)
        except Exception as exc:  # keep the other benchmarks' results
            notes[name] = f"failed: {type(exc).__name__}: {exc}"
            echo(f"[{name}] FAILED\n{traceback.format_exc()}")
            continue
        notes[name] = f"ok in {time.perf_counter() - t0:.1f} s"
        for note in getattr(mod, "NOTES", []):
            notes[name] += f"; part failed: {note}"
            echo(f"[{name}] part failed: {note}")
        rows += new
        if out is not None:  # partial results survive an interrupted run
            out.mkdir(parents=True, exist_ok=True)
            write_json(out / "results.partial.json", machine, rows, notes)
    machine["loadavg_end"] = list(os.getloadavg())
    load = max(machine["loadavg_start"][0], machine["loadavg_end"][0])
    machine["shared"] = load > 0.75 * machine["cores_usable"]
    text = table(rows)
    echo(_machine_line(machine))
    echo(text)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "results.json", machine, rows, notes)
        notes_md = "\n".join(f"- {k}: {v}" for k, v in notes.items())
        (out / "results.md").write_text(_machine_line(machine) + "\n\n" + text + "\n\n" + notes_md + "\n")
        plot(out / "scaling.png", rows, machine)
        echo(f"wrote {out / 'results.json'}, {out / 'results.md'}, {out / 'scaling.png'}")
    return {"machine": machine, "rows": rows, "notes": notes}


def _machine_line(m: dict) -> str:
    return (f"Machine: {m['cpu_model']}, {m['cores_usable']} usable cores "
            f"(load {m['loadavg_start'][0]:.2f} at start, {m['loadavg_end'][0]:.2f} at end), "
            f"Python {m['python']}, jax {m['jax']} ({m['jax_backend']}), numpy {m['numpy']}, "
            f"scipy {m['scipy']}, libigl {m['libigl']}; {m['float_modes']}; commit {m['git_commit']}."
            + (" Shared machine: other processes were running, so absolute times are pessimistic;"
               " the ratios, measured side by side in this run, are the comparable figures."
               if m.get("shared") else ""))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    p.add_argument("--quick", action="store_true", help="small sizes only (minutes, not tens of)")
    p.add_argument("--only", action="append", choices=sorted(BENCHMARKS), metavar="NAME",
                   help=f"run only this benchmark (repeatable): {', '.join(BENCHMARKS)}")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results folder (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=7, help="timed repeats per figure (median reported)")
    args = p.parse_args(argv)
    names = args.only or list(BENCHMARKS)
    res = run_suite(names, "quick" if args.quick else "full", args.repeats, args.out)
    return 1 if any(str(v).startswith("failed") for v in res["notes"].values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
