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


def table(rows: list[dict]) -> str:
    """A Markdown table: one line per row, speedups as `baseline time / this time`."""
    head = "| benchmark | case | precision | size | median | throughput | speedup | target |"
    lines = [head, "|" + "---|" * 8]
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
            f"{_time(r['median_s'])} | {_si(r['throughput'])} {r['unit']} | {sp} | {tgt_s} |"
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
