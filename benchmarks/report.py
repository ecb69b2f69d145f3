"""Table, JSON and scaling plot of benchmark rows."""

from __future__ import annotations

import json
from pathlib import Path


def _si(x: float) -> str:
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= scale:
            return f"{x / scale:.3g}{unit}"
    return f"{x:.3g}"


def _time(t: float) -> str:
    return f"{t * 1e3:.3g} ms" if t < 1 else f"{t:.3g} s"


DETAILS = (  # (key, label, format) shown in the table's details column when present
    ("iterations", "iterations", "{}"),
    ("converged", "converged", "{}"),
    ("uniformity", "max dev. from exact E", "{:.1e}"),
    ("first_call_s", "first call", "{:.3g} s"),
    ("maxrss_mb", "peak RSS", "{:.0f} MB"),
    ("max_abs_diff_E", "max dev. from jaxstrain E", "{:.1e}"),
    ("agreement_with_trifinder", "same triangle", "{:.4f}"),
    ("build_s", "build", "{:.3g} s"),
    ("cluster_startup_s", "cluster start", "{:.3g} s"),
    ("max_abs_diff_vs_local", "max dev. from local D", "{:.1e}"),
    ("cpu_s", "CPU (user + system)", "{:.3g} s"),
    ("cpu_s_per_call", "CPU", "{:.3g} s"),
    ("balance_iterations", "balancing iterations", "{}"),
    ("grid_n", "cubed sphere n", "{}"),
    ("two_mesh_surfaces_s", "both MeshSurfaces", "{:.3g} s"),
    ("error_median_of_diameter", "error vs truth (median, of diameter)", "{:.2%}"),
    ("error_max_of_diameter", "(max)", "{:.2%}"),
    ("median_abs_E1_before", "median abs E1 before", "{:.4f}"),
    ("median_abs_E1_after", "after", "{:.4f}"),
)


def _details(r: dict) -> str:
    return "; ".join(f"{label} {fmt.format(r[k])}" for k, label, fmt in DETAILS if k in r)


def table(rows: list[dict]) -> str:
    """A Markdown table: one line per row, speedups as `baseline time / this time`."""
    head = "| benchmark | case | precision | size | median | throughput | speedup | target | details |"
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        sp = ", ".join(f"{v:.3g}x vs {k}" for k, v in r.get("speedup", {}).items()) or (
            "baseline" if r.get("baseline") else "")
        tgt = r.get("target")
        if tgt is None:
            tgt_s = ""
        elif r.get("target_kind") == "max_s":
            tgt_s = f"<= {_time(tgt)}: {'met' if r['median_s'] <= tgt else 'MISSED'}"
        else:
            tgt_s = f">= {_si(tgt)}: {'met' if r['throughput'] >= tgt else 'MISSED'}"
        size = f"{r['size']:,}" + (f" ({r['x']:,} {r['x_label']})" if "x_label" in r else "")
        lines.append(
            f"| {r['benchmark']} | {r['case']} | {r['precision']} | {size} | "
            f"{_time(r['median_s'])} | {_si(r['throughput'])} {r['unit']} | {sp} | {tgt_s} | {_details(r)} |"
        )
    return "\n".join(lines)


def write_json(path: Path, machine: dict, rows: list[dict], notes: dict) -> None:
    path.write_text(json.dumps({"machine": machine, "notes": notes, "rows": rows}, indent=1))


def plot(path: Path, rows: list[dict], machine: dict) -> None:
    """Log-log throughput against size, one panel per benchmark, one line per case and precision."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r.get("plot", True)]
    benches = list(dict.fromkeys(r["benchmark"] for r in rows))
    if not benches:
        return
    fig, axes = plt.subplots(1, len(benches), figsize=(4.6 * len(benches), 3.8), squeeze=False)
    for ax, bench in zip(axes[0], benches, strict=True):
        sub = [r for r in rows if r["benchmark"] == bench]
        cases = list(dict.fromkeys(r["case"] for r in sub))
        for key in dict.fromkeys((r["case"], r["precision"]) for r in sub):
            pts = sorted((r.get("x", r["size"]), r["throughput"]) for r in sub
                         if (r["case"], r["precision"]) == key)
            x, y = zip(*pts, strict=True)
            ax.loglog(x, y, "o-" if key[1] == "float32" else "s--", ms=3, lw=1,
                      color=f"C{cases.index(key[0]) % 10}",
                      label=f"{key[0]} [{key[1][5:]}]")
        ax.set_title(bench, fontsize=9)
        ax.set_xlabel(sub[0].get("x_label", "size"))
        ax.set_ylabel(sub[0]["unit"])
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=5.5)
    fig.suptitle(f"jaxstrain benchmarks — {machine['cpu_model']}, {machine['cores_usable']} cores, "
                 f"jax {machine['jax']}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


INTRO = """## Benchmarks

`python -m benchmarks` (or `python benchmarks/run.py`) runs the suite; `--quick` keeps to small
sizes, `--only NAME` runs one of `mesh_strain`, `grid_strain`, `relax`, `locate`, `parameterisation`,
`similarity`,
and `--out DIR` (default `benchmarks/results/`, git-ignored) receives `results.json` (machine,
every timing sample), `results.md` and the scaling plot `scaling.png`. Every figure is the median
of repeated calls after a warm-up call, synchronised with `block_until_ready`, and measured in
the same run as its baselines; *speedup* is baseline time / jaxstrain time. Baselines live in
`benchmarks/`: a vectorised NumPy per-face strain, libigl's `grad` operator, a NumPy
`neighbors` evaluator, and a NumPy + `scipy.sparse` implementation of the same relaxation
iteration (`benchmarks/scipy_relax.py`). The benchmarks are not part of `pytest`; only a smoke
test at tiny sizes is (`tests/test_benchmarks.py`).
"""


def headline(rows: list[dict]) -> list[dict]:
    """Rows at the largest size of each size sweep, plus every relaxation and similarity row."""
    sweeps = {"mesh_strain", "grid_strain", "locate", "relax_scaling", "parameterisation"}
    biggest: dict = {}
    for r in rows:
        if r["benchmark"] in sweeps:
            key = (r["benchmark"], r["case"], r["precision"])
            if key not in biggest or r.get("x", r["size"]) > biggest[key].get("x", biggest[key]["size"]):
                biggest[key] = r
    keep = {id(r) for r in biggest.values()}
    return [r for r in rows if r["benchmark"] not in sweeps or id(r) in keep]


def readme_section(results: dict, plot_path: str = "docs/benchmarks.png") -> str:
    """The README's benchmark section from a `results.json` dict: intro, machine, headline table, plot."""
    from benchmarks.run import _machine_line

    rows = results["rows"]
    slopes = {r["loglog_slope"] for r in rows if "loglog_slope" in r}
    slope = (f"Relaxation cost per iteration grows as size^{slopes.pop():.2f} "
             "(log-log slope of the levels=1 sweep).\n\n" if slopes else "")
    notes = "\n".join(f"- {k}: {v}" for k, v in results["notes"].items())
    return (f"{INTRO}\n{_machine_line(results['machine'])}\n\n{table(headline(rows))}\n\n{slope}"
            f"The full table (every size) is in `results.md`. Run notes:\n{notes}\n\n"
            f"![benchmark scaling]({plot_path})\n")


def merge(results: list[dict]) -> dict:
    """Several runs' results as one (rows concatenated; notes prefixed by each run's mode)."""
    machine = dict(results[0]["machine"])
    machine["loadavg_start"] = [max(r["machine"]["loadavg_start"][0] for r in results)] * 3
    machine["loadavg_end"] = [max(r["machine"].get("loadavg_end", r["machine"]["loadavg_start"])[0]
                                  for r in results)] * 3
    machine["shared"] = any(r["machine"].get("shared") for r in results)
    notes = {}
    for r in results:
        mode = r["notes"].get("mode", "?")
        when = f"{mode} mode, commit {r['machine'].get('git_commit')}, {r['machine'].get('time_utc')}, " \
               f"load {r['machine']['loadavg_start'][0]:.1f}"
        notes.update({k: f"{v} ({when})" for k, v in r["notes"].items() if k != "mode"})
    return {"machine": machine, "notes": notes, "rows": [x for r in results for x in r["rows"]]}


if __name__ == "__main__":  # python -m benchmarks.report a.json [b.json ...] [--plot out.png] > section.md
    import sys

    args = sys.argv[1:]
    out_png = None
    if "--plot" in args:
        k = args.index("--plot")
        out_png = Path(args[k + 1])
        args = args[:k] + args[k + 2:]
    res = merge([json.loads(Path(a).read_text()) for a in args])
    if out_png is not None:
        plot(out_png, res["rows"], res["machine"])
    print(readme_section(res))
